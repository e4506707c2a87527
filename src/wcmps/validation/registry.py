"""``wcmps validate NAME``: run a shipped case, compare with analytic or measured data,
write ``metrics.json``, plots and a short report."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..analysis.metrics import grade, interpolate_series, metric, nrmse
from ..analysis.plots import overlay, snapshot
from ..analysis.released_column import initial_pressure
from ..case.loader import load_case, parse_override
from ..errors import WcmpsError
from ..model import Model
from ..output.atomic import atomic_write_text
from ..particles import FLUID
from ..simulation import Simulation
from . import incline, overfall, seawall
from .monitor import Monitor

DATA = Path(__file__).parent / "data"


def cases_dir() -> Path:
    """The shipped cases, package data (``cases/`` of a checkout links to them)."""
    return Path(__file__).resolve().parents[1] / "cases"


@dataclass
class Validation:
    summary: str
    case: str
    evaluate: Callable  # (sim, out, quick) -> dict of metrics
    quick: tuple[str, ...] | Callable[[], list[str]] = ()  # overrides of ``--quick``
    # full runs only: (the user's overrides) -> overrides applied before them
    setup: Callable[[tuple[str, ...]], list[str]] | None = None
    # () -> a callable run after every step (Simulation.on_step), e.g. to record a series
    monitor: Callable[[], Callable] | None = None
    # (OUT) -> metrics of a finished run in OUT, for those judged from their output alone
    from_folder: Callable[[Path], dict] | None = None


def simulate(case_file: Path, out: Path, overrides: list[str], on_step=None) -> Simulation:
    case = load_case(case_file, overrides)
    model = Model(case, str(case_file))
    out.mkdir(parents=True, exist_ok=True)
    for f in out.glob("checkpoints/*.h5"):
        f.unlink()
    sim = Simulation(model, out, str(case_file))
    sim.overrides = list(overrides)  # so that comparison runs of a validation keep them
    sim.on_step = on_step
    sim.prepare()
    sim.run()
    snapshot(model, out / "snapshot_final.png")
    return sim


def probes_table(sim) -> dict[str, np.ndarray]:
    a = sim.probes.array()
    return {c: a[:, k] for k, c in enumerate(sim.probes.columns)}


# -- V1 hydrostatic ---------------------------------------------------------------------
def _hydrostatic(sim, out: Path, quick: bool) -> dict:
    m = sim.model
    tab = probes_table(sim)
    t = tab["time"]
    late = t >= 0.5 * t[-1]
    rho, g = m.water.density, abs(m.case.physics.gravity[-1])
    # The free surface: the top particle averaged over the level probes spread across the
    # tank ("surface*"). At one x the top particle rides on the surface's noise: a bump of
    # 0.3 l0 over the centre probe moved its reading by 1.2 mm (docs/validation.md).
    surface = np.mean([tab[c][late].mean() for c in tab if c.startswith("h_surface")])
    # The weight of the water above a probe, from the fill: the fluid's volume N l0^D spread
    # over the tank floor (ignores the fluid's 0.1-1 % compression). Reported beside the
    # depth below the top particle, which a denser top layer shifts (docs/validation.md).
    tank = m.case.walls[0]
    floor_area = float(np.prod(np.subtract(tank.max, tank.min)[:-1]))
    fill_top = tank.min[-1] + int((m.particles.kind == FLUID).sum()) * m.l0**m.dim / floor_area
    errs, errs_fill, depths, means = [], [], [], []
    for pr in m.case.output.pressure_probes:
        z = surface - pr.position[-1]
        p = tab[f"p_{pr.name}"][late].mean()
        depths.append(z)
        means.append(p)
        if z > 2.0 * m.l0:
            errs.append(abs(p - rho * g * z) / (rho * g * z))
            zf = fill_top - pr.position[-1]
            errs_fill.append(abs(p - rho * g * zf) / (rho * g * zf))
    # particle-wise, at the end: p − ρ g z below the first two layers, z below the surface
    P = m.particles
    f = P.kind == FLUID
    depth = surface - P.x[f, -1]
    deep = depth > 2.0 * m.l0
    noise = float(np.std(P.p[f][deep] - rho * g * depth[deep]) / (rho * g * (surface - tank.min[-1])))
    ke = tab["kinetic_energy"]
    early_peak = ke[t <= 0.25 * t[-1]].max()
    mid_ke = ke[(t >= 0.25 * t[-1]) & (t < 0.5 * t[-1])].mean()
    late_ke = ke[t >= 0.75 * t[-1]].mean()
    f = m.particles.kind == FLUID
    inside = np.all((m.particles.x[f] >= np.asarray(m.case.walls[0].min) - 1e-9)
                    & (m.particles.x[f] <= np.asarray(m.case.walls[0].max) + 1e-9), axis=1)
    zz = np.linspace(0, max(depths), 20)
    overlay(out / "pressure.png", f"{m.case.case.name}: mean pressure, t > {0.5 * t[-1]:.2g} s",
            "depth z (m)", "p (Pa)", [
                {"x": zz, "y": rho * g * zz, "label": "ρ g z"},
                {"x": depths, "y": means, "label": "wcmps", "style": "o"}])
    overlay(out / "kinetic_energy.png", "kinetic energy", "t (s)", "E_k (J/m)" if m.dim == 2 else "E_k (J)",
            [{"x": t, "y": ke, "label": "fluid"}])
    tol = 0.02 if m.dim == 2 else 0.03
    return {
        "pressure_rel_error_max": metric(max(errs), tol),
        "pressure_rel_error_max_vs_fill_weight": {"value": max(errs_fill)},
        "pressure_noise_over_rho_g_H": {
            "value": noise, "note": "std over the fluid particles below the first two layers "
            "of p − ρ g z at the end, z below the surface, over ρ g H"},
        "particles_left_tank": metric(float((~inside).sum()), 0.0),
        # "Decays": the last quarter holds less than a tenth of the start-up peak and less
        # than the second quarter.
        "kinetic_energy_late_over_early_peak": metric(late_ke / early_peak, 0.1),
        "kinetic_energy_late_over_second_quarter": metric(late_ke / mid_ke, 1.0),
    }


# -- V2 Poiseuille ----------------------------------------------------------------------
def channel_half_width(case) -> float:
    """Half the height spanned by all fluid fills (one fill, or one per row)."""
    return 0.5 * (max(f.max[1] for f in case.fluid) - min(f.min[1] for f in case.fluid))


def poiseuille_profile(sim) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    m = sim.model
    f = m.particles.kind == FLUID
    y, u = m.particles.x[f, 1], m.particles.u[f, 0]
    G, mu = m.case.physics.gravity[0] * m.water.density, m.water.viscosity
    h = channel_half_width(m.case)
    exact = G * (h * h - y * y) / (2 * mu)
    umax = G * h * h / (2 * mu)
    err = math.sqrt(np.mean((u - exact) ** 2)) / umax
    return err, y, u, exact


def _poiseuille(sim, out: Path, quick: bool) -> dict:
    err, y, u, exact = poiseuille_profile(sim)
    o = np.argsort(y)
    metrics = {"l2_error_over_umax": metric(err, 0.02)}
    series = [{"x": y[o], "y": exact[o], "label": "analytic"},
              {"x": y, "y": u, "label": f"l0 = {sim.model.l0:g}", "style": "."}]
    if not quick:
        # Convergence: the same case at two finer spacings.
        l0s, errs = [sim.model.l0], [err]
        for k in (2, 4):
            l0 = sim.model.l0 / k
            s2 = simulate(Path(sim.file), out / f"l0_{l0:g}", sim.overrides + [f"particles.l0={l0}",
                          f"domain.max=[{16 * l0}, 0.75]", f"fluid=[{{min=[0.0,-0.5],max=[{16 * l0},0.5]}}]",
                          f"walls=[{{type='box',min=[0.0,-0.75],max=[{16 * l0},-0.5]}},"
                          f"{{type='box',min=[0.0,0.5],max=[{16 * l0},0.75]}}]",
                          "output.checkpoint_interval=10.0"])
            e2, y2, u2, _ = poiseuille_profile(s2)
            l0s.append(l0)
            errs.append(e2)
        order = np.polyfit(np.log(l0s), np.log(errs), 1)[0]
        metrics["convergence"] = {"l0": l0s, "error": errs, "observed_order": float(order)}
        metrics["error_decreases_with_l0"] = metric(float(errs[-1] < errs[0]), 1.0, upper=False)
    overlay(out / "profile.png", "Poiseuille flow", "y", "u", series)
    return metrics


def bingham_velocity(d, G: float, h: float, tau: float, mu: float):
    """Analytic Bingham Poiseuille speed at distance d from a wall (cases.md V2)."""
    d = np.minimum(d, h - tau / G)
    return (G * (h * d - d * d / 2) - tau * d) / mu


BINGHAM_ACROSS, BINGHAM_END = 100, 0.1


def bingham_summary(metrics: dict, sim) -> dict:
    """The plug figures of a Bingham run (value, simulated, exact of each metric), its steps
    and wall time: what the Bingham scripts print."""
    return {k: {kk: v[kk] for kk in ("value", "simulated", "exact")} if isinstance(v, dict)
            else v for k, v in metrics.items()} | {"steps": sim.model.steps,
                                                   "wall_time_s": sim.stats["wall_time_s"]}


def bingham_warm_start(across: int, end: float) -> list[str]:
    """Overrides that start the Bingham channel of ``poiseuille_bingham.toml`` from the
    analytic profile at ``across`` rows (periodic length 16 l0), to time ``end``: each fluid
    row is its own fill moving at the analytic speed of its centre, so that only the
    difference to the discrete steady state has to decay (relaxation time about 0.09),
    not the start-up from rest (steady from t ≈ 0.5, 25 times the steps at 100 across)."""
    l0, h = 1.0 / across, 0.5
    L = 16 * l0
    rows = []
    for k in range(across):
        y0 = -h + k * l0
        u = bingham_velocity(h - abs(y0 + 0.5 * l0), G=1.0, h=h, tau=0.2, mu=1.0)
        rows.append(f"{{min=[0.0,{y0:.9f}],max=[{L:.9f},{y0 + l0:.9f}],velocity=[{u:.9f},0.0]}}")
    walls = (f"walls=[{{type='box',min=[0.0,-0.75],max=[{L:.9f},-0.5]}},"
             f"{{type='box',min=[0.0,0.5],max=[{L:.9f},0.75]}}]")
    return [f"particles.l0={l0:.12g}", f"time.end={end}", f"domain.max=[{L:.9f}, 0.75]",
            "fluid=[" + ",".join(rows) + "]", walls]


def _bingham_setup(overrides: tuple[str, ...]) -> list[str]:
    """The validation's warm start at 100 across, or at the spacing a ``--set
    particles.l0=...`` gives (the rows are laid out for it). A ``time.end`` of the user's
    is applied after these overrides and wins."""
    across = BINGHAM_ACROSS
    for o in overrides:
        keys, l0 = parse_override(o)
        if keys == ["particles", "l0"]:
            ok = isinstance(l0, (int, float)) and l0 > 0 and 1.0 / l0 >= 4
            across = round(1.0 / l0) if ok else 0
            if not ok or abs(across * l0 - 1.0) > 1e-9:
                raise WcmpsError(f"poiseuille_bingham: particles.l0 = {l0} must divide the "
                                 "channel width 1 into whole rows (e.g. 0.0125 for 80 across)")
    return bingham_warm_start(across, BINGHAM_END)


def plug_edge(d: np.ndarray, u: np.ndarray) -> float:
    """Plug edge of a Bingham profile u(d), d the distance from the wall: the vertex x_e of
    the least-squares fit u = u_p − A (x_e − d)² for d < x_e, u = u_p beyond (the analytic
    form of cases.md V2, whose shear rate vanishes at x_e). A threshold such as "where u
    reaches 99 % of the plug speed" reads even the exact profile 0.03 short of the edge and
    cannot resolve less than one spacing."""
    best, edge = np.inf, float(d.max())
    for xe in np.linspace(0.0, float(d.max()), 2001)[1:]:
        basis = np.column_stack([np.ones_like(d), -np.clip(xe - d, 0.0, None) ** 2])
        coef, *_ = np.linalg.lstsq(basis, u, rcond=None)
        r = float(np.sum((basis @ coef - u) ** 2))
        if r < best:
            best, edge = r, float(xe)
    return edge


def _poiseuille_bingham(sim, out: Path, quick: bool) -> dict:
    """Plug speed and plug edge against cases.md V2 (Bingham)."""
    m = sim.model
    mat = m.water
    f = m.particles.kind == FLUID
    y, u = m.particles.x[f, 1], m.particles.u[f, 0]
    G, mu, tau = m.case.physics.gravity[0] * mat.density, mat.viscosity, mat.yield_stress
    h = channel_half_width(m.case)
    plug_speed = (h * G - tau) ** 2 / (2 * mu * G)
    edge_exact = h - tau / G  # distance of the plug edge from the wall
    d = h - np.abs(y)
    edge = plug_edge(d, u)
    xw = np.linspace(0, h, 200)
    exact = bingham_velocity(xw, G, h, tau, mu)
    overlay(out / "profile.png", "Bingham Poiseuille flow", "distance from the wall", "u",
            [{"x": xw, "y": exact, "label": "analytic"},
             {"x": d, "y": u, "label": f"wcmps, l0 = {m.l0:g}", "style": "."}])
    rows = len(m.case.fluid)
    return {
        "started_from": (f"the analytic profile ({rows} rows across)" if rows > 1 else "rest")
        + f", to t = {m.time:.4g}",
        "plug_speed_rel_error": metric(abs(u.max() - plug_speed) / plug_speed, 0.03)
        | {"simulated": float(u.max()), "exact": plug_speed},
        "plug_edge_rel_error": metric(abs(edge - edge_exact) / edge_exact, 0.03)
        | {"simulated": edge, "exact": edge_exact},
    }


# -- V4 static bed ----------------------------------------------------------------------
def _bed_pressure(out: Path, m, since: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Depth below the initial bed surface and p_s of the sediment particles with C = 1,
    averaged over the snapshots after ``since``; and the L2 error relative to
    (ρ_sat − ρ_w) g depth."""
    from ..analysis.profiles import snapshots
    from ..output.vtk import read_vtu

    bed_top = max(f.max[-1] for f in m.case.fluid if f.phase == "sediment")
    g = abs(m.case.physics.gravity[-1])
    depth, ps = None, []
    for t, path in snapshots(out):
        if t < since:
            continue
        pts, d, _ = read_vtu(path)
        order = np.argsort(d["id"])
        sel = (d["kind"][order] == FLUID) & (d["phase"][order] == 1)
        if depth is None:
            depth = bed_top - pts[order][sel, m.dim - 1]
            keep = d["volume_fraction"][order][sel] > 0.999
        ps.append(d["effective_pressure"][order][sel])
    p_mean = np.mean(ps, axis=0)[keep]
    depth = depth[keep]
    exact = (m.rho_sat - m.water.density) * g * depth
    return depth, p_mean, float(np.sqrt(np.mean((p_mean - exact) ** 2) / np.mean(exact**2)))


def _static_bed(sim, out: Path, quick: bool) -> dict:
    m = sim.model
    tab = probes_table(sim)
    t = tab["time"]
    after = t >= 0.2
    g = abs(m.case.physics.gravity[-1])
    depth, p_s, err = _bed_pressure(out, m, 0.75 * t[-1])
    metrics = {
        "sediment_speed_max_after_0.2s": metric(float(tab["u_max_sediment"][after].max()), 1e-3),
        "effective_pressure_l2_rel_error": metric(err, 0.05),
        "sediment_speed_max_last_quarter": {"value": float(tab["u_max_sediment"][t >= 0.75 * t[-1]].max())},
    }
    zz = np.linspace(0, depth.max(), 20)
    series = [{"x": zz, "y": (m.rho_sat - m.water.density) * g * zz, "label": "(ρ_sat − ρ_w) g d"},
              {"x": depth, "y": p_s, "label": f"wcmps, {m.case.physics.effective_pressure}",
               "style": "."}]
    speeds = [{"x": t, "y": tab["u_max_sediment"], "label": "sediment"},
              {"x": t, "y": tab["u_max_water"], "label": "water"}]
    if not quick:
        # The same bed with the raw (smoothed) total pressure in the rheology (§8).
        s2 = simulate(Path(sim.file), out / "total_pressure",
                      sim.overrides + ["physics.effective_pressure='total'"])
        tab2 = probes_table(s2)
        d2, p2, err2 = _bed_pressure(out / "total_pressure", s2.model, 0.75 * t[-1])
        metrics["total_pressure_option"] = {
            "effective_pressure_l2_rel_error": err2,
            "sediment_speed_max_after_0.2s": float(tab2["u_max_sediment"][tab2["time"] >= 0.2].max())}
        series.append({"x": d2, "y": p2, "label": "wcmps, total", "style": "."})
        speeds.append({"x": tab2["time"], "y": tab2["u_max_sediment"], "label": "sediment, total"})
    overlay(out / "effective_pressure.png", "Static bed: effective pressure", "depth below the bed "
            "surface (m)", "p_s (Pa)", series)
    overlay(out / "speeds.png", "Static bed: largest speed of each phase", "t (s)", "|u| max (m/s)",
            speeds, logy=True)
    return metrics


# -- S1 erodible dam break ----------------------------------------------------------------
PROFILE_TIMES = (0.25, 0.50, 0.75, 1.00)


def _profile_volumes(rows, t) -> dict[str, float]:
    """∫ bed dx and ∫ (free surface − bed)⁺ dx of the profiles at time t (m² in 2D)."""
    prof = {}
    for tt, xv, z, iface in rows:
        if tt == t:
            prof.setdefault(iface, []).append((xv, z))
    xb, zb = np.asarray(sorted(prof["bed"])).T
    xf, zf = np.asarray(sorted(prof["free_surface"])).T
    depth = np.clip(zf - np.interp(xf, xb, zb, left=0.0, right=0.0), 0.0, None)
    return {"bed": float(np.trapezoid(zb, xb)), "water": float(np.trapezoid(depth, xf))}


def _erodible_dam_break(sim, out: Path, quick: bool) -> dict:
    from ..analysis.plots import write_snapshots
    from ..analysis.profiles import run_profiles, snapshots, write_profiles_csv
    from ..output.vtk import read_vtu

    m = sim.model
    case = m.case
    tab = probes_table(sim)
    t = tab["time"]
    water = next(f for f in case.fluid if f.phase == "water")
    bed = next(f for f in case.fluid if f.phase == "sediment")
    gate, h0, bed0 = water.max[0], water.max[-1] - water.min[-1], bed.max[-1]
    g = abs(case.physics.gravity[-1])
    wall_x = case.walls[0].max[0]
    # The front until it nears the downstream wall, against the dry-bed Ritter front.
    front = tab["front"] - gate
    free = (t > 0.05) & (tab["front"] < wall_x - 4 * m.l0)
    ratio = front[free] / (2 * math.sqrt(g * h0) * t[free])
    erosion = bed0 - tab["bed_gate"]
    times = [tt for tt in PROFILE_TIMES if tt <= t[-1] + 1e-9]
    rows, series = run_profiles(out, case, [0.0] + times)
    write_profiles_csv(out / "profiles.csv", [r for r in rows if r[0] > 0])
    overlay(out / "profiles.png", "Erodible dam break: free surface and bed", "x (m)",
            "elevation (m)", [s for s in series if not s["label"].endswith("t = 0 s")])
    v0, v1 = _profile_volumes(rows, 0.0), _profile_volumes(rows, times[-1]) if times else None
    write_snapshots(out, case, times)
    with open(out / "front_erosion.csv", "w") as fh:
        fh.write("time,front_x,erosion_depth_gate\n")
        for row in zip(t, tab["front"], erosion):
            fh.write(",".join(f"{v:.6g}" for v in row) + "\n")
    overlay(out / "front.png", "Erodible dam break: wave front", "t (s)", "x_front − x_gate (m)",
            [{"x": t, "y": front, "label": "wcmps"},
             {"x": t, "y": 2 * math.sqrt(g * h0) * t, "label": "Ritter, dry rigid bed", "style": "--"}])
    overlay(out / "erosion.png", "Erodible dam break: erosion depth at the gate", "t (s)",
            "depth (m)", [{"x": t, "y": erosion, "label": "wcmps"}])
    _, first = snapshots(out)[0]
    _, d0, _ = read_vtu(first)
    P = m.particles
    counts = {ph: [int(np.sum((d0["kind"] == FLUID) & (d0["phase"] == k))),
                   int(np.sum((P.kind == FLUID) & (P.phase == k)))]
              for k, ph in ((0, "water"), (1, "sediment"))}
    metrics = {
        "reached_end_time": metric(float(t[-1]), case.time.end - 1e-9, upper=False),
        "particles_lost": metric(float(sum(a - b for a, b in counts.values())), 0.0),
        "front_over_ritter_max": metric(float(ratio.max()) if len(ratio) else math.nan, 1.0),
        "erosion_depth_gate_max_m": {"value": float(np.nanmax(erosion))},
        "front_at": {f"{tt:g}": float(np.interp(tt, t, tab["front"])) for tt in times},
        "erosion_depth_gate_at": {f"{tt:g}": float(np.interp(tt, t, erosion)) for tt in times},
        "fluid_particles_start_end": counts,
    }
    if v1 is not None:
        metrics["bed_volume_rel_change"] = metric(abs(v1["bed"] / v0["bed"] - 1), 0.05)
        metrics["water_volume_rel_change"] = metric(abs(v1["water"] / v0["water"] - 1), 0.05)
    return metrics


# -- V5 dry granular collapse -------------------------------------------------------------
def _granular_collapse(sim, out: Path, quick: bool) -> dict:
    """Runout and final height against Lube et al. 2005 (planar collapse, a < 1.15)."""
    m = sim.model
    tab = probes_table(sim)
    t = tab["time"]
    col = m.case.fluid[0]
    L0, H = col.max[0] - col.min[0], col.max[-1] - col.min[-1]
    a = H / L0
    runout = (tab["front"] - col.min[0] - L0) / L0
    expected = 1.2 * a if a < 2.3 else 1.9 * a ** (2 / 3)
    last = t >= t[-1] - 0.1
    creep = float(np.polyfit(t[last], tab["front"][last], 1)[0]) if last.sum() > 2 else math.nan
    metrics = {
        "runout_rel_error": metric(abs(runout[-1] - expected) / expected, 0.20)
        | {"simulated": float(runout[-1]), "lube_2005": expected, "aspect_ratio": a},
        "front_speed_at_end_m_s": {"value": creep},
    }
    if a < 1.15:
        # the summit undisturbed: the height at the wall stays H, judged to 5 % (a spacing
        # of the top particle at l0 = H/20)
        h_end = float(tab["h_wall"][-1])
        metrics["final_height_rel_error"] = metric(abs(h_end - H) / H, 0.05) | {
            "simulated": h_end, "expected": H}
    series = [{"x": t, "y": runout, "label": f"wcmps, {m.case.physics.effective_pressure}"},
              {"x": t, "y": np.full_like(t, expected), "label": "Lube et al. 2005", "style": "--"}]
    if not quick:
        # §8 as written for dry grains: p_s = the smoothed total pressure.
        s2 = simulate(Path(sim.file), out / "total_pressure",
                      sim.overrides + ["physics.effective_pressure='total'"])
        tab2 = probes_table(s2)
        r2 = (tab2["front"] - col.min[0] - L0) / L0
        metrics["total_pressure_option"] = {"runout": float(r2[-1]),
                                            "final_height": float(tab2["h_wall"][-1])}
        series.append({"x": tab2["time"], "y": r2, "label": "wcmps, total (p̃)"})
    overlay(out / "runout.png", f"Granular column collapse, a = {a:g}", "t (s)",
            "(L − L0)/L0", series)
    snapshot(m, out / "snapshot_speed.png")
    return metrics


# -- V3 dam breaks ----------------------------------------------------------------------
KO_FRONTS = [
    ("pysph", DATA / "koshizuka_oka1996/front_pysph_digitisation.csv", 1.0),
    ("dualsphysics", DATA / "koshizuka_oka1996/front_dualsphysics_digitisation.txt", None),
]
# K&O's own MPS front (computed): a code-to-code reference, reported without tolerance.
KO_MPS = DATA / "koshizuka_oka1996/front_mps_pysph_digitisation.csv"
# Gate accelerations (m/s², from rest) of the gate sensitivity; 1000 is all but impulsive.
KO_GATE_ACCELERATIONS = (5.0, 10.0, 20.0, 50.0, 1000.0)


def _ko_front(sim) -> tuple[np.ndarray, np.ndarray, float]:
    """T = t sqrt(2g/L) and Z = (front − column's wall)/L of a K&O run."""
    col = sim.model.case.fluid[0]
    L = col.max[0] - col.min[0]
    tab = probes_table(sim)
    return tab["time"] * math.sqrt(2 * 9.81 / L), (tab["front"] - col.min[0]) / L, L


def _ko_references() -> list[tuple[str, np.ndarray]]:
    refs = []
    for name, path, tscale in KO_FRONTS:
        ref = _read_front(path)
        if tscale is None:  # times in s for a 1 m column: T = t sqrt(2 g / 1)
            ref[:, 0] = ref[:, 0] * math.sqrt(2 * 9.81)
        refs.append((name, ref[(ref[:, 0] > 0) & (ref[:, 1] < 4.0)]))
    return refs


def _nrmse_at(ref: np.ndarray, t, y) -> float:
    """NRMSE of the series (t, y) at the reference's times inside it (method.md §16)."""
    inside, pred = interpolate_series(ref[:, 0], t, y)
    return nrmse(ref[inside, 1], pred)


def _koshizuka_oka(sim, out: Path, quick: bool) -> dict:
    m = sim.model
    T, Z, L = _ko_front(sim)
    metrics, series = {}, [{"x": T, "y": Z, "label": f"wcmps, l0 = L/{L / m.l0:.0f}"}]
    refs = _ko_references()
    for name, ref in refs:
        v = _nrmse_at(ref, T, Z)
        metrics[f"front_nrmse_{name}"] = (metric(v, 0.10) | {"grade": grade(v)}
                                          | _best_delay(ref, T, Z, L))
        series.append({"x": ref[:, 0], "y": ref[:, 1], "label": f"K&O 1996 ({name} digitisation)",
                       "style": "o"})
    mps = _read_front(KO_MPS)
    mps = mps[(mps[:, 0] > 0) & (mps[:, 1] < 4.0)]
    metrics["front_nrmse_vs_ko_mps_1996"] = {
        "value": _nrmse_at(mps, T, Z),
        "ko_mps_vs_measured_pysph": _nrmse_at(dict(refs)["pysph"], mps[:, 0], mps[:, 1]),
        "note": "K&O's own MPS front (computed, gate removed at once), reported"}
    series.append({"x": mps[:, 0], "y": mps[:, 1], "label": "K&O 1996 MPS (computed)",
                   "style": "k:"})
    metrics["back_wall_foot_pressure"] = _ko_foot_pressure(sim, out)
    if not quick:
        metrics["gate_from_rest"], gate_series = _ko_gate_sensitivity(sim, out, refs)
        series[1:1] = gate_series
    overlay(out / "front.png", "Collapse of a water column: surge front", "T = t sqrt(2g/L)",
            "Z = x/L", series)
    return metrics


def _ko_foot_pressure(sim, out: Path) -> dict:
    """The pressure at the foot of the back wall (probe ``foot``) over 0.1 < t√(g/H) < 0.5,
    before the rarefaction of a shallow-water release would reach it, against ρ g × depth
    (tol. 5 %); reported beside it, the incompressible pressure there at the instant of the
    release (analysis/released_column.py: 0.37 ρ g H for this column), which bounds what a
    column released at once can hold there."""
    m = sim.model
    col, pr = m.case.fluid[0], m.case.output.pressure_probes
    probe = next(p for p in pr if p.name == "foot")
    width, height = col.max[0] - col.min[0], col.max[1] - col.min[1]
    rho, g = m.water.density, abs(m.case.physics.gravity[-1])
    x, y = probe.position[0] - col.min[0], probe.position[1] - col.min[1]
    hydro = rho * g * (height - y)
    tab = probes_table(sim)
    T = tab["time"] * math.sqrt(g / height)
    sel = (T > 0.1) & (T < 0.5)
    ratio = float(tab["p_foot"][sel].mean() / hydro)
    released = float(initial_pressure(x, y, width, height)) * height / (height - y)
    overlay(out / "back_wall_foot.png", "Pressure at the foot of the back wall", "t sqrt(g/H)",
            "p / (ρ g depth)", [
                {"x": T, "y": tab["p_foot"] / hydro, "label": "wcmps"},
                {"x": [0.0, 0.5], "y": [1.0, 1.0], "label": "hydrostatic", "style": "k--"},
                {"x": [0.0, 0.5], "y": [released, released],
                 "label": "incompressible, at the release", "style": "k:"}])
    return metric(abs(ratio - 1.0), 0.05) | {
        "p_over_rho_g_depth": ratio, "window_t_sqrt_g_over_H": [0.1, 0.5],
        "incompressible_at_release": released,
        "note": "a column released at once holds the incompressible value at t = 0+, not the "
                "hydrostatic one (analysis/released_column.py)"}


def _ko_gate_sensitivity(sim, out: Path, refs) -> tuple[dict, list]:
    """Reported, no tolerance: the same column behind a gate lifted from rest at several
    accelerations (koshizuka_oka_gate.toml). The experiment's gate motion is not known."""
    result, series = {}, []
    for a in KO_GATE_ACCELERATIONS:
        s = simulate(cases_dir() / "koshizuka_oka_gate.toml", out / f"gate_a{a:g}",
                     sim.overrides + [f"walls.1.motion.acceleration={a}"])
        T, Z, _ = _ko_front(s)
        result[f"{a:g} m/s2"] = {f"front_nrmse_{name}": _nrmse_at(ref, T, Z)
                                 for name, ref in refs}
        if a in (10.0, 1000.0):
            series.append({"x": T, "y": Z, "label": f"wcmps, gate lifted at {a:g} m/s²",
                           "style": "--"})
    return result, series


def _best_delay(ref, T, Z, L) -> dict:
    """Reported beside the NRMSE, no tolerance: the constant delay of the simulated front
    that fits the reference best, and the NRMSE with it. A gate that takes time to clear the
    column (not modelled) delays a measured front by a constant in the first place."""
    best = (math.inf, 0.0)
    for d in np.arange(0.0, 0.5001, 0.005):
        inside, pred = interpolate_series(ref[:, 0] - d, T, Z)
        if inside.all():
            best = min(best, (nrmse(ref[:, 1], pred), d))
    return {"best_delay_s": best[1] / math.sqrt(2 * 9.81 / L), "best_delay_T": best[1],
            "nrmse_with_best_delay": best[0]}


def _read_front(path: Path) -> np.ndarray:
    rows = []
    for line in path.read_text().splitlines():
        parts = line.replace(",", " ").split()
        try:
            rows.append([float(parts[0]), float(parts[1])])
        except (ValueError, IndexError):
            continue
    return np.asarray(rows)


def _lobovsky(sim, out: Path, quick: bool) -> dict:
    m = sim.model
    tab = probes_table(sim)
    H = m.case.fluid[0].max[1]
    T = tab["time"] * math.sqrt(9.81 / H)
    metrics = {}
    series = []
    levels = {"H1": "H1_2", "H2": "H2_3", "H3": "H3_3", "H4": "H4_4"}
    for probe, tag in levels.items():
        ref = np.loadtxt(DATA / f"lobovsky2014/waterLevel/Fig16_WaterLevels_{tag}.dat", comments="#")
        ref = ref[ref[:, 0] <= T[-1]]
        v = _nrmse_at(ref, T, tab[f"h_{probe}"] / H)
        metrics[f"level_{probe}_nrmse"] = metric(v, 0.30) | {"grade": grade(v)}
        series += [{"x": T, "y": tab[f"h_{probe}"] / H, "label": f"{probe} wcmps"},
                   {"x": ref[:, 0], "y": ref[:, 1], "label": f"{probe} measured", "style": "--"}]
    overlay(out / "water_levels.png", "Lobovsky 2014, H = 0.3 m: water levels", "t sqrt(g/H)", "h/H", series)
    ref = np.loadtxt(DATA / "lobovsky2014/pressure/Fig18_peak_event_5_sensors_5.dat", comments="#")
    p = tab["p_P1"] / (m.water.density * 9.81 * H)
    t_imp_ref = ref[np.argmax(ref[:, 1] > 0.5), 0]
    t_imp = T[np.argmax(p > 0.5)] if (p > 0.5).any() else math.nan
    window = (3.3, 5.5)
    plat_ref = ref[(ref[:, 0] >= window[0]) & (ref[:, 0] <= window[1]), 1].mean()
    sel = (T >= window[0]) & (T <= window[1])
    plat = p[sel].mean() if sel.any() else math.nan
    metrics["impact_time_rel_error"] = metric(abs(t_imp - t_imp_ref) / t_imp_ref, 0.05) | {
        "simulated": float(t_imp), "measured": float(t_imp_ref)}
    metrics["plateau_rel_error"] = metric(abs(plat - plat_ref) / plat_ref, 0.30) | {
        "simulated": float(plat), "measured": float(plat_ref), "window": list(window)}
    metrics["peak_p_over_rho_g_H"] = {"simulated": float(p.max()), "measured": float(ref[:, 1].max())}
    # The raw WC-MPS signal is spiky; a running mean over ΔT = 0.05 (about 9 ms) shows the
    # plateau that the metrics compare.
    k = max(1, int(round(0.05 / np.median(np.diff(T)))))
    smooth = np.convolve(p, np.ones(k) / k, mode="same")
    # the raw signal's noise over the plateau: its departure from that running mean
    metrics["sensor1_raw_noise_on_plateau"] = {
        "std_p_over_rho_g_H": float(np.std((p - smooth)[sel])) if sel.any() else math.nan,
        "raw_peak": float(p.max()), "running_mean_window_t_sqrt_g_over_H": 0.05}
    overlay(out / "pressure_P1.png", "Lobovsky 2014: sensor 1 (3 mm above the floor)", "t sqrt(g/H)",
            "p/(ρ g H)", [{"x": T, "y": p, "label": "wcmps (raw)", "style": "-"},
                          {"x": T, "y": smooth, "label": "wcmps (running mean, ΔT = 0.05)"},
                          {"x": ref[:, 0], "y": ref[:, 1], "label": "measured"}])
    return metrics


# -- open channel (method.md §14) ---------------------------------------------------------
def _channel_ends(m) -> tuple[float, float]:
    """x of the channel's inflow and outflow sections."""
    secs = m.open.sections
    return (next(s.a[0] for s in secs if s.kind == "inflow"),
            next(s.a[0] for s in secs if s.kind == "outflow"))


class ChannelMonitor(Monitor):
    """Every step: the accounting identity (§14.3) against the fluid present. Every 0.02 s
    after the start-up (``START`` s): the discharge through the 0.1 m window that ends
    0.1 m before the outflow (x = 1.35 m in open_channel: Σ u_x l0^dim / 0.1 m, per unit
    width in 2D), the depth in 0.1 m bins from 0.1 m after the inflow to 0.1 m before the
    outflow (the top fluid particle + l0/2) and the fluid count.

    The start-up: the fill starts at the outflow's level, 2.7 mm below the depth the channel
    settles to, and fills up by about 90 particles, overshooting; the discharge near the
    outlet reaches the inflow's at about 5 s (a wave against the flow, √(gh) − U = 0.5 m/s,
    crosses the 1.5 m channel in 3 s: two crossings). So the window starts at 6 s (half the
    run in a shorter one, ``--quick``)."""

    START = 6.0

    EVERY = 0.02

    def __init__(self):
        super().__init__()
        self.t, self.q, self.n, self.h = [], [], [], []

    def sample(self, m) -> None:
        P = m.particles
        f = P.kind == FLUID
        x, u = P.x[f], P.u[f]
        x_in, x_out = _channel_ends(m)
        window = (x[:, 0] > x_out - 0.2) & (x[:, 0] < x_out - 0.1)
        self.q.append(float(u[window, 0].sum()) * m.l0**m.dim / 0.1)
        edges = np.arange(x_in + 0.1, x_out - 0.09, 0.1)
        b = np.digitize(x[:, 0], edges) - 1
        h = np.full(len(edges) - 1, np.nan)
        for k in range(len(h)):
            sel = b == k
            if sel.any():
                h[k] = x[sel, -1].max() + 0.5 * m.l0
        self.h.append(h)
        self.t.append(m.time)
        self.n.append(int(f.sum()))


class ChannelMonitor3D(ChannelMonitor):
    """The same in open_channel_3d, whose 0.6 m channel settles sooner: a wave against the
    flow (√(gh) − U = 0.27 m/s) crosses it twice in 4.4 s."""

    START = 4.5


def _open_channel(sim, out: Path, quick: bool) -> dict:
    mon: ChannelMonitor = sim.on_step
    m = sim.model
    unit = "m2_s" if m.dim == 2 else "m3_s"
    q_in = sum(d[f"discharge_{unit}"] for d in m.open.describe() if f"discharge_{unit}" in d)
    q = float(np.mean(mon.q))
    h = np.nanmean(np.array(mon.h), axis=0)
    n = np.array(mon.n, float)
    metrics = {
        "discharge_rel_error": metric(abs(q - q_in) / q_in, 0.03),
        "depth_rel_variation": metric(float(np.max(np.abs(h - h.mean())) / h.mean()), 0.03),
        "count_rel_variation": metric(float(np.max(np.abs(n - n.mean())) / n.mean()), 0.01),
        "accounting_exact": metric(float(mon.broken), 0.0),
        "window_s": [mon.t[0], mon.t[-1]], f"discharge_in_{unit}": q_in,
        f"discharge_out_{unit}": q, "depth_mean_m": float(h.mean()),
        "depth_by_bin_m": h.round(5).tolist(), "fluid_mean": float(n.mean()),
        "steps_checked": mon.steps, "accounting": m.accounting(),
        "fluid_count_every_0.5s": [int(c) for c in n[::25]],
    }
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
        x_in, x_out = _channel_ends(m)
        ax[0].plot(mon.t, mon.q, lw=0.8, label=f"x = {x_out - 0.15:g} m")
        ax[0].axhline(q_in, color="k", ls="--", label="inflow")
        ax[0].set_xlabel("t (s)"), ax[0].set_ylabel("q (m²/s)" if m.dim == 2 else "Q (m³/s)")
        ax[0].legend()
        ax[1].plot(x_in + 0.15 + 0.1 * np.arange(len(h)), h, "o-")
        ax[1].set_xlabel("x (m)"), ax[1].set_ylabel("mean depth (m)")
        fig.tight_layout()
        fig.savefig(out / "open_channel.png", dpi=110)
        plt.close(fig)
    except Exception:  # plots are a convenience
        pass
    return metrics


CASES: dict[str, Validation] = {
    "hydrostatic": Validation("V1 still water in a 2D tank (pressure vs rho g z)", "hydrostatic.toml",
                              _hydrostatic, ("time.end=1.0", "particles.l0=0.02")),
    "hydrostatic_3d": Validation("V1 still water in a 3D tank", "hydrostatic_3d.toml", _hydrostatic,
                                 ("time.end=0.3", "particles.l0=0.02")),
    "poiseuille": Validation("V2 Newtonian Poiseuille flow (profile error, convergence)",
                             "poiseuille.toml", _poiseuille, ("time.end=0.5",)),
    "poiseuille_bingham": Validation(
        "V2 Bingham Poiseuille flow (plug speed and edge; 100 rows across, started from the "
        "analytic profile)", "poiseuille_bingham.toml", _poiseuille_bingham,
        ("time.end=0.3", "materials.water.regularization_m=200.0"), _bingham_setup),
    "static_bed": Validation("V4 saturated sand bed under still water (at rest, effective pressure)",
                             "static_bed.toml", _static_bed, ("time.end=0.5", "particles.l0=0.01")),
    "erodible_dam_break": Validation(
        "S1 dam break over an erodible bed (Fraccarollo & Capart 2002): conservation, front, "
        "erosion, profiles", "erodible_dam_break.toml", _erodible_dam_break,
        ("particles.l0=0.005",)),
    "granular_collapse": Validation(
        "V5 dry granular column collapse, runout vs Lube et al. 2005", "granular_collapse.toml",
        _granular_collapse, ("particles.l0=0.01", "time.end=0.6")),
    "koshizuka_oka": Validation("V3 water-column collapse, surge front vs Koshizuka & Oka 1996",
                                "koshizuka_oka.toml", _koshizuka_oka, ("particles.l0=0.0146",)),
    "lobovsky": Validation("V3 dam break, wall pressure and water levels vs Lobovsky 2014",
                           "lobovsky.toml", _lobovsky, ("particles.l0=0.02",)),
    "open_channel": Validation(
        "Open channel fed by an inflow, drained by an outflow with a level (method.md §14): "
        "discharge, depth, particle count, accounting", "open_channel.toml", _open_channel,
        ("time.end=3.0",), monitor=ChannelMonitor),
    "open_channel_3d": Validation(
        "The open channel in 3D, across a flume between side walls, through rectangular "
        "sections (method.md §14): discharge, depth, particle count, accounting",
        "open_channel_3d.toml", _open_channel, ("time.end=1.0", "particles.l0=0.02"),
        monitor=ChannelMonitor3D),
    "overfall": Validation(
        "Free overfall into a shallow pool (method.md §14, the seawall's geometry without "
        "sand): discharge, nappes vs ballistic trajectories, crest depth, impact, pool level",
        "overfall.toml", overfall.evaluate, ("time.end=1.0", "particles.l0=0.01"),
        monitor=overfall.OverfallMonitor),
    "overfall_sand": Validation(
        "The overfall over a sand bed (two phases through open boundaries): runs without a "
        "blow-up, sediment conserved exactly, sand leaving through the outflow counted",
        "overfall_sand.toml", overfall.evaluate_sand, ("time.end=0.3", "particles.l0=0.01"),
        monitor=overfall.SandMonitor),
    "granular_incline": Validation(
        "Steady dense granular flow down a rough incline vs the exact mu(I) (Bagnold) "
        "profile, at 23 and 25 degrees and 20 and 40 mm deep (20 rows each), from the exact "
        "profile and, 40 mm deep, from a jittered one",
        "granular_incline.toml", incline.evaluate, incline.quick, incline.setup,
        incline.monitor_for_shipped_run),
    "seawall_scour": Validation(
        "S2 scour behind a seawall by tsunami overflow, 120 s: sediment conserved, discharge "
        "in = out, no particle lost, d_s(t) at 40, 80, 120 s, profiles and snapshots",
        "seawall_scour.toml", seawall.evaluate,
        ("particles.l0=0.02", "time.end=2.0", "output.vtk_interval=0.25",
         "output.probe_interval=0.25"), from_folder=seawall.evaluate_folder),
}


def run(name: str, out: Path, quick: bool = False, overrides: tuple[str, ...] = ()) -> dict:
    """Run validation ``name`` into ``out``; ``overrides`` (``section.key=value``, applied
    after the quick ones) change the shipped case, e.g. its spacing."""
    if name not in CASES:
        raise WcmpsError(f"unknown validation case '{name}'; `wcmps validate --list` lists them")
    v = CASES[name]
    case_file = cases_dir() / v.case
    if quick:
        first = list(v.quick() if callable(v.quick) else v.quick)
    else:
        first = v.setup(tuple(overrides)) if v.setup else []
    sim = simulate(case_file, out, first + list(overrides), v.monitor() if v.monitor else None)
    metrics = v.evaluate(sim, out, quick)
    return report(name, v, out, metrics,
                   {"l0": sim.model.l0, "particles": sim.model.particles.n,
                    "steps": sim.model.steps, "wall_time_s": sim.stats["wall_time_s"],
                    "quick": quick, "overrides": list(overrides)})


def judge_run(name: str, run: Path) -> dict:
    """Validation ``name`` of a finished run in ``run`` (``wcmps run``, maybe continued with
    ``wcmps restart``), without running it again; metrics.json and report.md go there."""
    if name not in CASES:
        raise WcmpsError(f"unknown validation case '{name}'; `wcmps validate --list` lists them")
    v = CASES[name]
    if v.from_folder is None:
        raise WcmpsError(f"validation '{name}' records its series while it runs; it cannot "
                         "judge a finished run (run `wcmps validate` instead)")
    for need in ("case.resolved.toml", "summary.json", "particles.pvd"):
        if not (run / need).exists():
            raise WcmpsError(f"{run / need}: not found; expected the folder of a finished run")
    summary = json.loads((run / "summary.json").read_text())
    case = load_case(run / "case.resolved.toml")
    return report(name, v, run, v.from_folder(run),
                   {"l0": case.particles.l0, "particles": sum(summary["particles"].values()),
                    "steps": summary["steps"], "wall_time_s": summary["wall_time_s"],
                    "quick": False, "overrides": [], "from_run": str(run)})


def report(name: str, v: Validation, out: Path, metrics: dict, run_info: dict) -> dict:
    passed = all(mv.get("pass", True) for mv in metrics.values() if isinstance(mv, dict))
    result = {"case": name, "pass": passed, "metrics": metrics, "run": run_info}
    atomic_write_text(out / "metrics.json", json.dumps(result, indent=2) + "\n")
    lines = [f"# Validation: {name}", "", v.summary, ""]
    if run_info["overrides"]:
        lines += ["Case changed with: " + ", ".join(f"`{o}`" for o in run_info["overrides"]), ""]
    lines += [f"Result: {'PASS' if passed else 'FAIL'}", "",
              "| metric | value | tolerance | pass |", "|---|---|---|---|"]
    for k, mv in metrics.items():
        if isinstance(mv, dict) and "value" in mv:
            lines.append(f"| {k} | {mv['value']:.4g} | {mv.get('tolerance', '—')} | "
                         f"{mv.get('pass', '—')} |")
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
    return result
