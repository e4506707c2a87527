"""Simulation: the run loop, output schedules, checkpoints, progress and the run summary."""

from __future__ import annotations

import json
import logging
import math
import sys
import time as wall
from pathlib import Path

import numpy as np

from .case.loader import dump_case
from .errors import BlowUp
from .model import Model
from .output.atomic import atomic_write_text
from .errors import CaseError
from .output.checkpoint import (checkpoint_name, clean_temporaries, latest_good_checkpoint,
                                list_checkpoints, prune_checkpoints, save_checkpoint)
from .output.probes import Probes
from .output.vtk import PVDWriter, write_vtu
from .particles import Particles
from .threads import ThreadChooser, requested

log = logging.getLogger("wcmps")


class Schedule:
    """Fires at multiples of ``interval`` in physical time (never when interval is None)."""

    def __init__(self, interval: float | None, next_time: float = 0.0):
        self.interval = interval
        self.next = next_time if interval else math.inf

    def due(self, t: float) -> bool:
        return t >= self.next - 1e-12 * max(1.0, abs(t))

    def advance(self, t: float) -> None:
        if self.interval:
            k = math.floor(t / self.interval + 1e-9) + 1
            self.next = k * self.interval


class Progress:
    """One-line progress on a terminal: physical time, steps/s, ETA."""

    def __init__(self, end: float, enabled: bool, label: str = ""):
        self.end = end
        self.label = label
        self.enabled = enabled and sys.stderr.isatty()
        self.last = 0.0
        self.next_tenth = 1

    def update(self, t: float, steps_per_s: float, dt: float, accounting=None) -> None:
        """At time t, running at steps_per_s with steps of dt: the ETA follows from these.
        ``accounting`` (a callable, with open boundaries) adds the particle counts (§14.3)
        to the log lines."""
        eta_s = (self.end - t) / max(dt, 1e-300) / max(steps_per_s, 1e-9)
        # no rate yet (the first step of a run or of a restart): no ETA either
        eta = f"ETA {eta_s:.0f} s" if steps_per_s > 0 else "ETA unknown"
        if t >= self.next_tenth * 0.1 * self.end:
            # Without a terminal (batch jobs) the log gets a line every tenth of the run.
            self.next_tenth = int(10 * t / self.end) + 1
            if not self.enabled:
                log.info("%st = %.4g s (%d %%), %.0f steps/s, %s%s", self.label, t,
                         min(100, 100 * t / self.end), steps_per_s, eta,
                         _accounting_text(accounting()) if accounting else "")
        now = wall.monotonic()
        if not self.enabled or now - self.last < 0.5:
            return
        self.last = now
        frac = min(1.0, t / self.end)
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        sys.stderr.write(f"\r{self.label}[{bar}] t = {t:.4g}/{self.end:g} s  "
                         f"{steps_per_s:,.0f} steps/s  {eta} ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def _accounting_text(acc: dict) -> str:
    """'; water 1200 + 340 in − 330 out − 0 removed = 1210' for each phase present."""
    return "".join(f"; {ph} {a['initial']} + {a['entered']} in - {a['left']} out - "
                   f"{a['removed']} removed = {a['present']}" for ph, a in acc.items()
                   if any(a.values()))


def particle_set(case) -> dict[str, object]:
    """The case keys that fix the particle set of a run (its fills, spacing, walls, domain,
    and the densities baked into each particle's ρ0), flattened to dotted names: a
    checkpoint carries them, and a restart refuses to change them."""
    data = case.model_dump(mode="json", include={"domain", "particles", "fluid", "walls"})
    for name in ("inflow", "outflow"):  # only when there are sections: older fingerprints
        if getattr(case, name):
            data[name] = [s.model_dump(mode="json") for s in getattr(case, name)]
    data["materials"] = {"water": {"density": case.materials.water.density}}
    if case.materials.sediment is not None:
        sd = case.materials.sediment
        data["materials"]["sediment"] = {"grain_density": sd.grain_density,
                                         "packing": sd.packing}
    flat: dict[str, object] = {}

    def walk(prefix: str, v) -> None:
        if isinstance(v, dict):
            for k, w in v.items():
                walk(f"{prefix}.{k}" if prefix else str(k), w)
        elif isinstance(v, list) and v and all(isinstance(w, dict) for w in v):
            for k, w in enumerate(v):
                walk(f"{prefix}.{k}", w)
        else:
            flat[prefix] = v
    walk("", data)
    return flat


def particle_fields(model: Model) -> dict[str, np.ndarray]:
    """What a VTK snapshot holds; derived fields are computed only when written."""
    P = model.particles
    fields = {"velocity": P.u, "pressure": P.p, "number_density": P.nd / model.n0,
              "strain_rate": P.e_mag, "viscosity": P.eta,
              "kind": P.kind, "phase": P.phase, "id": P.id, "speed": np.sqrt((P.u**2).sum(1))}
    if model.mu_i is not None:
        # effective_pressure: p_s on sediment (§8), the smoothed pressure p̃ on water.
        fields |= {"volume_fraction": P.conc, "effective_pressure": P.p_s,
                   "inertial_number": P.inertial, "density": P.rho}
    if model.still_bed is not None:
        fields["still"] = P.still  # 1: held at rest (physics/still_bed.py)
    return fields


class Simulation:
    """Runs a model to ``case.time.end`` writing into ``out``."""

    def __init__(self, model: Model, out: Path, file: str = "<case>"):
        self.model = model
        self.out = Path(out)
        self.file = file
        o = model.case.output
        self.vtk = Schedule(o.vtk_interval)
        self.ckpt = Schedule(o.checkpoint_interval)
        self.probe_sched = Schedule(o.probe_interval)
        self.probes = Probes(model)
        self.stats = {"dt_min": math.inf, "dt_max": 0.0, "limit_steps": {}, "rebuilds": 0,
                      "guarded": 0, "speed_warned": False, "wall_time_s": 0.0,
                      "particle_steps": 0.0}
        self.vtk_count = 0
        self.pvd: PVDWriter | None = None
        self.threads: ThreadChooser | None = None
        # The wall clock of the run so far: what earlier segments (before a restart) took,
        # and when this one started; checkpoints store the sum, so that the summary's wall
        # time and particle-steps/s cover the whole run, as its step count does.
        self._wall_before = 0.0
        self._segment_start: float | None = None
        # called as on_step(model) after every step (validations record series with it)
        self.on_step = None
        # the bar on a terminal; off, the log gets a line every tenth (a study's runs)
        self.progress_bar = True

    # -- files --------------------------------------------------------------------------
    def prepare(self) -> None:
        (self.out / "vtk").mkdir(parents=True, exist_ok=True)
        (self.out / "checkpoints").mkdir(exist_ok=True)
        atomic_write_text(self.out / "case.resolved.toml", dump_case(self.model.case))
        self.pvd = PVDWriter(self.out / "particles.pvd")
        self._log_header()

    def _log_header(self) -> None:
        m = self.model
        c = m.particles.counts()
        log.info("case %s (%s), %dD, l0 = %g m, r_e = %g l0", m.case.case.name, self.file, m.dim,
                 m.l0, m.re / m.l0)
        log.info("particles: %s", ", ".join(f"{k} {v}" for k, v in c.items() if v))
        log.info("n0 = %.6g, lambda = %.6g l0^2, c0 = %g m/s, eta_max = %g Pa s", m.n0,
                 m.lattice.lam / m.l0**2, m.case.physics.c0, m.eta_max())
        if m.mu_i is not None:
            sd = m.sediment
            log.info("sediment: mu(I) mu1 = %g, mu2 = %g, I0 = %g, d = %g m, m = %g s, "
                     "eta_max = %g Pa s (cap), rho_sat = %g kg/m3, effective pressure %s",
                     sd.mu1, sd.mu2, sd.i0, sd.diameter, sd.regularization_m, sd.eta_max,
                     m.rho_sat, m.case.physics.effective_pressure)
        for w in m.movers.describe(m.case.time.end) if m.movers else []:
            log.info("walls[%d] moves: %d particles, velocity %s m/s, acceleration %s m/s2, "
                     "from %g s to %s s, %.4g m by the end", w["wall"], w["particles"],
                     w["velocity"], w["acceleration"] or "impulsive", w["start"],
                     w["stop"] or "the end", w["travel_by_end_m"])
        for d in m.open.describe():
            log.info("%s: %s", d.pop("section"), ", ".join(f"{k} {v}" for k, v in d.items()))
        log.info("first dt = %.4g s (%s limit)", m.dt, m.dt_limit)

    def write_vtk(self) -> None:
        m = self.model
        if m.updates_materials:
            m.update_materials(for_output=True)  # the water's C and |E| (derived fields)
        name = f"particles_{self.vtk_count:06d}.vtu"
        write_vtu(self.out / "vtk" / name, m.particles.x, particle_fields(m), time=m.time)
        self.pvd.add(m.time, f"vtk/{name}")
        self.vtk_count += 1

    def write_probes(self) -> None:
        if self.probes.active:
            atomic_write_text(self.out / "probes.csv", self.probes.csv())

    def write_checkpoint(self) -> None:
        m = self.model
        arrays = m.particles.state()
        arrays["probes"] = self.probes.array()
        # The positions at the list's last build: the restart builds the same list from them
        # (Model), so that writing a checkpoint changes nothing in the run.
        arrays["x_built"] = m.nlist.x_built
        self._clock_wall_time()
        attrs = {"time": m.time, "steps": m.steps, "removed": m.removed, "next_id": m.particles.next_id,
                 "load_start": m.load_start,
                 "vtk_count": self.vtk_count, "vtk_next": self.vtk.next, "ckpt_next": self.ckpt.next,
                 "probe_next": self.probe_sched.next, "stats": self.stats,
                 "particle_set": particle_set(m.case)}
        if m.open:
            # the counters of §14.3; the buffers themselves are particles (kinds, ids)
            attrs["open_boundaries"] = m.open.save() | {
                "initial": m.initial_by_phase.tolist(), "removed": m.removed_by_phase.tolist()}
        folder = self.out / "checkpoints"
        save_checkpoint(folder / checkpoint_name(m.steps), arrays, attrs)
        prune_checkpoints(folder, m.case.output.keep_checkpoints)
        self.write_probes()

    @classmethod
    def resume(cls, case, out: Path, file: str, step: int | None = None) -> "Simulation":
        """The run in ``out`` from its newest readable checkpoint (or the one at ``step``),
        continued exactly: the same bits as if it had never stopped. Checkpoints after the
        one taken are removed: the run writes them again."""
        folder = out / "checkpoints"
        gone = clean_temporaries(out)
        if gone:
            log.info("removed %d temporary file(s) of an interrupted write", len(gone))
        kept = list_checkpoints(folder)
        if step is not None and step not in [s for s, _ in kept]:
            names = ", ".join(str(s) for s, _ in kept) or "none"
            raise CaseError(str(folder), None, f"no checkpoint at step {step} (kept: {names})")
        # the newest that reads back, up to ``step``; newer ones that do not are set aside
        found = latest_good_checkpoint(folder, warn=log.warning, upto=step)
        if found is None:
            raise CaseError(str(folder), None, "no readable checkpoint to restart from")
        path, arrays, attrs = found
        _check_particle_set(case, attrs, path)  # before anything is removed
        probes = arrays.pop("probes")
        x_built = arrays.pop("x_built", None)
        if x_built is None:
            log.warning("%s has no neighbour-list positions (an older format): the run goes "
                        "on from it, but not to the bit", path.name)
        particles = Particles.from_state(case.dim, arrays, attrs["next_id"])
        model = Model(case, file, particles=particles, x_built=x_built)
        for s, p in kept:  # the model built (its inputs read): nothing can refuse it now
            if p.name > path.name and p.exists():
                p.unlink()
        model.time, model.steps, model.removed = attrs["time"], attrs["steps"], attrs["removed"]
        model.load_start = attrs.get("load_start", 0.0)
        if model.open and "open_boundaries" in attrs:
            ob = attrs["open_boundaries"]
            model.open.load(ob)
            model.initial_by_phase[:] = ob["initial"]
            model.removed_by_phase[:] = ob["removed"]
        model.place_walls()
        sim = cls(model, out, file)
        sim.vtk.next, sim.ckpt.next = attrs["vtk_next"], attrs["ckpt_next"]
        sim.probe_sched.next = attrs["probe_next"]
        sim.vtk_count = attrs["vtk_count"]
        sim.stats = attrs["stats"]
        sim.probes.rows = probes.tolist()
        sim.pvd = PVDWriter.load(out / "particles.pvd") if (out / "particles.pvd").exists() \
            else PVDWriter(out / "particles.pvd")
        sim.pvd.truncate_after(model.time)
        log.info("restart from %s at t = %.6g s, step %d", path.name, model.time, model.steps)
        return sim

    # -- loop ---------------------------------------------------------------------------
    def run(self, end: float | None = None) -> dict:
        m = self.model
        end = m.case.time.end if end is None else end
        progress = Progress(end, m.case.output.progress and self.progress_bar)
        st = self.stats
        self.threads = ThreadChooser(requested())
        t0 = wall.perf_counter()
        self._wall_before, self._segment_start = st["wall_time_s"], t0
        steps0 = m.steps
        status = "completed"
        message = ""
        try:
            if m.steps == 0:
                if m.case.time.relaxation > 0.0 and "relaxation" not in st:
                    self.relax()  # timed apart from the run
                    t0 = self._segment_start = wall.perf_counter()
                self._outputs(first=True)
            max_steps = m.case.time.max_steps or math.inf
            while m.time < end - 1e-12 * end and m.steps < max_steps:
                ts = wall.perf_counter()
                info = m.step()
                self.threads.step_done(wall.perf_counter() - ts)
                st["dt_min"] = min(st["dt_min"], info.dt)
                st["dt_max"] = max(st["dt_max"], info.dt)
                st["limit_steps"][info.limit] = st["limit_steps"].get(info.limit, 0) + 1
                st["rebuilds"] += int(info.rebuilt)
                st["guarded"] += info.guarded
                st["particle_steps"] += m.particles.n
                if not st["speed_warned"] and info.u_max > m.case.physics.c0 / 10:
                    st["speed_warned"] = True
                    log.warning("t = %.4g s: max|u| = %.3g m/s exceeds c0/10 = %.3g m/s; "
                                "density errors may exceed 1 %% (raise physics.c0)", m.time,
                                info.u_max, m.case.physics.c0 / 10)
                if self.on_step is not None:
                    self.on_step(m)
                self._outputs()
                el = wall.perf_counter() - t0
                rate = (m.steps - steps0) / el if el > 0 else 0.0
                progress.update(m.time, rate, info.dt, m.accounting if m.open else None)
        except BlowUp as e:
            status, message = "blew_up", str(e)
            log.error("blow-up: %s", e)
            kept = list_checkpoints(self.out / "checkpoints")
            if kept:
                log.error("the last good checkpoint is kept: %s (`wcmps restart` goes on "
                          "from it)", kept[-1][1])
            else:
                log.error("no checkpoint had been written yet (output.checkpoint_interval = "
                          "%s): nothing to restart from", m.case.output.checkpoint_interval)
        finally:
            progress.close()
            self._clock_wall_time()
            self._segment_start = None
        if status == "completed":
            self.write_checkpoint()
            self.write_probes()
        summary = self.summary(status, message)
        atomic_write_text(self.out / "summary.json", json.dumps(summary, indent=2) + "\n")
        if m.open:
            log.info("accounting%s", _accounting_text(summary["accounting"]))
        log.info("%s: %d steps to t = %.6g s in %.1f s (%.3g particle-steps/s)", status,
                 summary["steps"], m.time, st["wall_time_s"], summary["particle_steps_per_s"])
        if status != "completed":
            raise BlowUp(message)
        return summary

    def relax(self) -> None:
        """``time.relaxation``: the initial fill settles before t = 0 (``Model.relax``)."""
        m = self.model
        duration = m.case.time.relaxation
        log.info("relaxation: %g s of physical time from the initial lattice, then u = 0, t = 0",
                 duration)
        progress = Progress(duration, m.case.output.progress and self.progress_bar, "relaxation: ")
        t0 = last = wall.perf_counter()

        def report(model: Model) -> None:
            nonlocal last
            now = wall.perf_counter()
            self.threads.step_done(now - last)
            last = now
            el = now - t0
            rate = model.steps / el if el > 0 else 0.0
            progress.update(model.time, rate, model.dt)

        try:
            info = m.relax(duration, report, m.case.time.max_steps)
        finally:
            progress.close()
        info["wall_time_s"] = wall.perf_counter() - t0
        self.stats["relaxation"] = info
        log.info("relaxation done: %d steps in %.1f s; kinetic energy %.3g J at its end (peak "
                 "%.3g J), now 0", info["steps"], info["wall_time_s"], info["kinetic_energy_end"],
                 info["kinetic_energy_peak"])

    def _outputs(self, first: bool = False) -> None:
        m = self.model
        t = m.time
        if self.probes.active and (first or self.probe_sched.due(t) or not self.probe_sched.interval):
            self.probes.sample()
            self.probe_sched.advance(t)
        if self.vtk.due(t):
            self.write_vtk()
            self.vtk.advance(t)
        if self.ckpt.due(t) and not first:
            self.write_checkpoint()
            self.ckpt.advance(t)
        elif first:
            self.ckpt.advance(t)

    def _clock_wall_time(self) -> None:
        if self._segment_start is not None:
            self.stats["wall_time_s"] = (self._wall_before
                                         + wall.perf_counter() - self._segment_start)

    def summary(self, status: str, message: str = "") -> dict:
        m, st = self.model, self.stats
        total = sum(st["limit_steps"].values()) or 1
        return {
            "case": m.case.case.name, "status": status, "message": message,
            "steps": m.steps, "physical_time": m.time, "wall_time_s": st["wall_time_s"],
            "particle_steps_per_s": st["particle_steps"] / st["wall_time_s"] if st["wall_time_s"] else 0.0,
            "particles": {k: v for k, v in m.particles.counts().items()},
            "dt_min": st["dt_min"] if math.isfinite(st["dt_min"]) else None, "dt_max": st["dt_max"],
            "dt_limit_share": {k: v / total for k, v in st["limit_steps"].items()},
            "neighbor_rebuilds": st["rebuilds"], "wall_put_backs": st["guarded"],
            "particles_removed": m.removed,
            "accounting": m.accounting(),
            "n0": m.n0, "lambda_over_l0sq": m.lattice.lam / m.l0**2, "eta_max": m.eta_max(),
            "kinetic_energy": m.kinetic_energy(),
            "threads": self.threads.report() if self.threads else None,
        } | ({"relaxation": st["relaxation"]} if "relaxation" in st else {})


def _default_of(key: str, missing):
    """The schema's default of a section field a fingerprint may lack: one written before
    the field existed was taken with that default (e.g. ``inflow.0.profile``)."""
    from .case.schema import Inflow, Outflow

    parts = key.split(".")
    cls = {"inflow": Inflow, "outflow": Outflow}.get(parts[0])
    field = cls.model_fields.get(parts[-1]) if cls is not None and len(parts) == 3 else None
    if field is None or field.is_required():
        return missing
    return field.default


def _check_particle_set(case, attrs: dict, path: Path) -> None:
    """A restart continues the saved particles: a case whose fills, spacing, walls or
    densities differ from the checkpoint's would join them to another n0, λ and wall set."""
    saved = attrs.get("particle_set")
    if saved is None:
        log.warning("%s carries no particle-set fingerprint (an older format): not checked",
                    path.name)
        return
    now = particle_set(case)
    missing = object()
    changed = sorted(k for k in set(saved) | set(now)
                     if saved.get(k, _default_of(k, missing)) != now.get(k))
    if changed:
        k = changed[0]
        raise CaseError(str(path), k, f"the checkpoint's particle set has {k} = "
                        f"{saved.get(k)!r}, the case now {now.get(k)!r}; a restart can change "
                        "time.end, outputs and physics, not the particles (start a new run)")
