"""``wcmps validate granular_incline``: steady dense granular flow down a rough incline.

The exact μ(I) solution (GDR MiDi 2004; Jop, Forterre & Pouliquen 2006) with the project's
own definitions: a dry layer of depth h on a no-slip base, gravity tilted by θ, p_s = ρ_bulk
g cosθ (h − y) (``column_mass``), I = γ̇ d / sqrt(p_s/ρ_grain) (method.md §9.2, dry).
In the steady state the shear stress over the pressure is tanθ at every depth, so μ(I) =
tanθ, I is uniform, and u(y) is the Bagnold profile of ``bagnold``.

Each run starts from that profile (every row of the fill moves at the exact speed of its
centre) and is judged over its last second: the row-averaged profile against the exact one
(L2 relative to the exact profile's RMS), the surface speed (the top row's mean), and the
kinetic energy's change over that second (steady: within 2 %, from a straight-line fit).
Every layer is 20 rows deep (the 20 mm ones at half the case's spacing). Two more start from
the profile with every particle moved at random (``particles.jitter``), so that the particles
leave their rows, and run 12 s; two at the case's spacing, 10 rows deep, are reported only.
Near the friction limit the solution is stiff: dI/I ≈ 8–12 dμ/μ for the beads here, so a
percent of error in the stress the discrete operators carry moves the shear rate by about
ten (docs/validation.md).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..analysis.metrics import metric
from ..analysis.plots import overlay
from ..particles import FLUID

LENGTH = 0.04  # the periodic length of the case file (20 l0 at 2 mm)
# (θ in degrees, depth h in m): the shipped case first, then the others of the full run.
# Every judged layer has as many rows as the shipped one (the 20 mm ones at half the case's
# l0): the rows within r_e of the free surface shear too little (docs/validation.md), a share
# of the layer that halves with the spacing.
RUNS = ((23.0, 0.04), (25.0, 0.04), (23.0, 0.02), (25.0, 0.02))
END, QUICK_END = 3.0, 1.0
# From a disordered start (particles.jitter) the particles leave their rows within seconds;
# these runs show the flow steady after that, judged over their last second like the others
JITTERED, JITTER, JITTERED_END = ((23.0, 0.04), (25.0, 0.04)), 0.05, 12.0
# reported, not judged: the 20 mm layers at the case's l0, 10 rows deep
COARSE = ((23.0, 0.02), (25.0, 0.02))


def inertial_number(theta: float, mu1: float, mu2: float, i0: float) -> float:
    """I with μ(I) = tanθ (§9.1); NaN outside μ1 < tanθ < μ2, where no steady flow exists."""
    t = math.tan(theta)
    return i0 * (t - mu1) / (mu2 - t) if mu1 < t < mu2 else math.nan


def bagnold(y, h: float, theta: float, sed, g: float = 9.81):
    """The steady speed at height y above the base: (2/3)(I/d) sqrt(φ g cosθ)
    (h^{3/2} − (h − y)^{3/2}), φ the packing (ρ_bulk/ρ_grain of dry grains)."""
    I = inertial_number(theta, sed.mu1, sed.mu2, sed.i0)
    a = 2.0 / 3.0 * I / sed.diameter * math.sqrt(sed.packing * g * math.cos(theta))
    return a * (h**1.5 - np.clip(h - np.asarray(y, float), 0.0, None) ** 1.5)


def overrides(theta_deg: float, h: float, l0: float, end: float, sed) -> list[str]:
    """The case at θ and depth h, every fill row moving at the exact speed of its centre."""
    th = math.radians(theta_deg)
    rows = []
    for k in range(round(h / l0)):
        y0 = k * l0
        u = float(bagnold(y0 + 0.5 * l0, h, th, sed))
        rows.append(f"{{min=[0.0,{y0:.9f}],max=[{LENGTH},{y0 + l0:.9f}],phase='sediment',"
                    f"velocity=[{u:.9f},0.0]}}")
    return [f"physics.gravity=[{9.81 * math.sin(th):.9f},{-9.81 * math.cos(th):.9f}]",
            f"domain.max=[{LENGTH},{h + 0.02:.9f}]", f"time.end={end}",
            "fluid=[" + ",".join(rows) + "]"]


class ProfileMonitor:
    """Every 0.01 s of the last second: the speeds summed over rows l0 high from the base and
    the rows' particle counts, the top row's mean speed and the kinetic energy."""

    EVERY = 0.01

    def __init__(self, h: float):
        self.h = h
        self.sums, self.counts, self.surface, self.energy = [], [], [], []
        self.next = None

    def __call__(self, m) -> None:
        if self.next is None:
            self.next = max(0.0, m.case.time.end - 1.0)
        if m.time < self.next:
            return
        self.next += self.EVERY
        P = m.particles
        f = P.kind == FLUID
        y, u = P.x[f, -1], P.u[f, 0]
        nb = round(self.h / m.l0)
        b = np.clip((y / m.l0).astype(int), 0, nb - 1)
        count = np.bincount(b, minlength=nb)
        self.sums.append(np.bincount(b, u, nb))
        self.counts.append(count)
        top = y > np.sort(y)[-count[-1] if count[-1] else -1] - 0.5 * m.l0
        self.surface.append(float(u[top].mean()))
        self.energy.append(m.kinetic_energy())


def judge(mon: ProfileMonitor, theta: float, sed, l0: float) -> dict:
    """The metrics of one run from its monitor."""
    h = mon.h
    yc = (np.arange(round(h / l0)) + 0.5) * l0
    exact = bagnold(yc, h, theta, sed)
    # rows the particles have left (the top one, when the top row settles into the hollows of
    # the row below) have no speed, and are left out of the L2
    count = np.sum(mon.counts, axis=0)
    prof = np.sum(mon.sums, axis=0) / np.where(count > 0, count, np.nan)
    held = count > 0
    us_exact = float(bagnold(h - 0.5 * l0, h, theta, sed))
    us = float(np.mean(mon.surface))
    ke = np.asarray(mon.energy)
    # the change over the last second from a straight line through its samples: the
    # disordered runs' kinetic energy wanders by a few percent between samples about a
    # steady mean, which the end points alone would take for a trend
    t = np.arange(len(ke)) * mon.EVERY
    trend = np.polyfit(t, ke, 1)[0] * (t[-1] - t[0]) / ke.mean()
    return {
        "profile_l2_rel": metric(float(np.sqrt(np.mean((prof[held] - exact[held]) ** 2)
                                               / np.mean(exact[held] ** 2))), 0.10)
        | {"rows_left_empty": int((~held).sum())},
        "surface_speed_rel_error": metric(abs(us / us_exact - 1), 0.10)
        | {"simulated": us, "exact": us_exact},
        "kinetic_energy_change_last_second": metric(abs(trend), 0.02)
        | {"signed": float(trend), "end_to_end": float(ke[-1] / ke[0] - 1)},
        "shear_rate_bottom_rows_over_exact": {
            "value": float(np.mean(np.diff(prof[:4]) / np.diff(exact[:4])))},
        "profile": {"y": yc[held].tolist(), "simulated": prof[held].tolist(),
                    "exact": exact[held].tolist()},
    }


def setup(user: tuple[str, ...], end: float = END) -> list[str]:
    """The shipped run's warm start, at the spacing and grains the user's overrides give."""
    from ..case.loader import load_case
    from .registry import cases_dir

    case = load_case(cases_dir() / "granular_incline.toml", list(user))
    return overrides(*RUNS[0], case.particles.l0, end, case.materials.sediment)


def quick() -> list[str]:
    return setup((), QUICK_END)


def evaluate(sim, out: Path, quick: bool) -> dict:
    """The shipped run (θ = 23°, h = 40 mm) and, in a full validation, the other three of
    ``RUNS``, the two of ``JITTERED`` and, reported only, the two of ``COARSE``; each
    measured by ``judge``."""
    from .registry import simulate

    m = sim.model
    sed = m.case.materials.sediment
    results = {}
    series = []
    # (θ, h, l0, how: "" judged from the profile, "jittered", or "coarse": reported only)
    runs = [(deg, h, m.l0 * h / RUNS[0][1], "") for deg, h in (RUNS[:1] if quick else RUNS)]
    if not quick:
        runs += [(deg, h, m.l0, "jittered") for deg, h in JITTERED]
        runs += [(deg, h, m.l0, "coarse") for deg, h in COARSE]
    for k, (deg, h, l0, how) in enumerate(runs):
        th = math.radians(deg)
        name = f"{deg:g}deg_{h * 1000:g}mm" + (f"_{how}" if how else "")
        if k == 0:
            mon = sim.on_step
        else:
            mon = ProfileMonitor(h)
            sets = [f"particles.l0={l0!r}"] + overrides(
                deg, h, l0, JITTERED_END if how == "jittered" else END, sed)
            if how == "jittered":
                sets.append(f"particles.jitter={JITTER}")
            folder = f"theta{deg:g}_h{h * 1000:g}mm" + (f"_{how}" if how else "")
            simulate(Path(sim.file), out / folder, sim.overrides + sets, mon)
        r = judge(mon, th, sed, l0)
        if how == "coarse":
            for v in r.values():
                v.pop("pass", None)
        r["rows"] = {"value": round(h / l0)}
        results[name] = r
        y = np.asarray(r["profile"]["y"])
        colour = RUNS.index((deg, h))  # the other runs dotted in their (θ, h)'s colour
        label = {"": "", "jittered": f", jittered start, {JITTERED_END:g} s",
                 "coarse": f", {round(h / l0)} rows"}[how]
        series += [{"x": y, "y": np.asarray(r["profile"]["simulated"]),
                    "style": f"C{colour}" + (":" if how else "-"),
                    "label": f"wcmps θ = {deg:g}°, h = {h * 1000:g} mm{label}"}]
        if not how:  # the exact profile is drawn once for each (θ, h)
            series.append({"x": y, "y": np.asarray(r["profile"]["exact"]),
                           "style": f"C{colour}--",
                           "label": "μ(I), exact (dashed)" if k == 0 else "_nolegend_"})
    overlay(out / "profiles.png", "Steady granular flow down an incline", "y (m)", "u (m/s)",
            series)
    metrics = {}
    for name, r in results.items():
        for key, v in r.items():
            metrics[f"{key}_{name}"] = v
    return metrics


def monitor_for_shipped_run() -> ProfileMonitor:
    return ProfileMonitor(RUNS[0][1])
