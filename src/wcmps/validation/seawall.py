"""``wcmps validate seawall_scour``: scour behind a seawall by tsunami overflow (cases.md S2).

Everything is read from the run's output folder (its VTK snapshots every 0.5 s, probes.csv
with the accounting, summary.json), so that the evaluation applies as well to a run made
with ``wcmps run`` and continued with ``wcmps restart`` across sessions
(``wcmps validate seawall_scour --from-run OUT``). Judged:

* the run reaches its end without a blow-up, and no particle is lost (spray removal);
* the sediment is conserved exactly: present + left + removed = initial, in the summary
  and in every row of probes.csv, with the accounting identity of both phases;
* the water discharge out equals the discharge in within 5 % over the last 20 s (the last
  sixth of a shorter run), from the accounting's counts: q = Δcount · l0² / Δt;
* the scour hole (analysis/scour.py) grows fast at first and then more slowly: d_s at
  40, 80 and 120 s (a third, two thirds and the end of a shorter run; with the hole's depth
  below the bed around it, and the mean and standard deviation of d_s over the 10 s before
  each mark, reported), and the mean rate over the first third above that over the rest,
  from those means (one snapshot's d_s scatters by about 5 %); the hole stays off the tank
  floor and its ridge inside the sand box.

Reported: the sediment flux over the downstream two thirds of the sand box carried by the
suspended particles (C < 0.5) and by the bed, and their sinking (analysis/transport.py).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..analysis.metrics import metric
from ..analysis.plots import overlay, write_snapshots
from ..analysis.profiles import run_profiles, write_profiles_csv
from ..analysis.scour import nearest, plot_scour, scour_series, write_scour_csv
from ..analysis.transport import transport

SNAPSHOT_AT = 5.0            # the paper's figure 10
EVERY = 0.5                  # d_s(t) sampled every half second (the d_s(t))


def _sand_box(case) -> tuple[float, float, float]:
    """(x0, x1, floor) of the sand: the fill of phase sediment."""
    f = next(f for f in case.fluid if f.phase == "sediment")
    return f.min[0], f.max[0], f.min[-1]


def _probes(out: Path) -> dict[str, np.ndarray]:
    lines = (out / "probes.csv").read_text().splitlines()
    cols = lines[0].split(",")
    a = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]]).reshape(-1, len(cols))
    return {c: a[:, k] for k, c in enumerate(cols)}


def evaluate(sim, out: Path, quick: bool) -> dict:
    return evaluate_folder(out)


def evaluate_folder(out: Path) -> dict:
    """The metrics of the run in ``out`` (a finished ``wcmps run``, or this validation's)."""
    from ..case.loader import load_case

    case = load_case(out / "case.resolved.toml")
    summary = json.loads((out / "summary.json").read_text())
    l0, dim = case.particles.l0, case.dim
    end = case.time.end
    x0, x1, floor = _sand_box(case)
    z0, rows = scour_series(out, case, (x0, x1), EVERY)
    write_scour_csv(out / "scour.csv", rows)
    plot_scour(out / "scour.png", rows, f"{case.case.name}: the scour hole")
    t = np.array([r["time"] for r in rows])
    ds = np.array([r["scour_depth"] for r in rows])
    marks = (40.0, 80.0, 120.0) if end >= 120.0 - 1e-9 else (end / 3, 2 * end / 3, end)
    at = {f"{tm:g}": float(np.interp(tm, t, ds)) for tm in marks}
    local = np.array([r["local_depth"] for r in rows])
    at_local = {f"{tm:g}": float(np.interp(tm, t, local)) for tm in marks}
    # d_s at one instant scatters by about 5 % between snapshots half a second apart (the
    # hole's floor is a few particles that the jet stirs): the mean over the span before each
    # mark is what a comparison of two runs should read
    span = max(min(10.0, end / 12), EVERY)
    near = {f"{tm:g}": slice(nearest(t, tm - span), nearest(t, tm) + 1) for tm in marks}
    mean_before = {k: float(ds[s].mean()) for k, s in near.items()}
    scatter_before = {k: float(ds[s].std()) for k, s in near.items()}
    # the rates from those means, at their spans' mean times (d_s = 0 at t = 0): one
    # snapshot's d_s can put the hole shallower at 120 s than at 40 s when it is not
    (d1, t1), (d3, t3) = ((mean_before[k], float(t[near[k]].mean()))
                          for k in (f"{marks[0]:g}", f"{marks[2]:g}"))
    early = d1 / t1
    late = (d3 - d1) / (t3 - t1)

    # profiles at the start and the marks, on one figure
    prows, series = run_profiles(out, case, [0.0, *marks])
    write_profiles_csv(out / "profiles.csv", prows)
    overlay(out / "profiles.png", f"{case.case.name}: bed and free surface", "x (m)",
            "elevation (m)", series)
    snap = [min(SNAPSHOT_AT, end)]
    write_snapshots(out, case, snap, ("speed", "volume_fraction", "viscosity", "phase"))
    write_snapshots(out, case, snap, ("speed",), vectors=True)  # the eddy and reverse current

    # the accounting, as it went (probes.csv) and at the end
    pr = _probes(out)
    acc = summary["accounting"]
    sed = acc["sediment"]
    balance = abs(sed["present"] + sed["left"] + sed["removed"] - sed["initial"])
    broken = 0
    for ph in ("water", "sediment"):
        e, lf, r, p = (pr[f"{c}_{ph}"] for c in ("entered", "left", "removed", "present"))
        broken += int(np.count_nonzero(p[0] + e - lf - r != p))
    window = min(20.0, end / 6)
    tp = pr["time"]
    k0 = nearest(tp, tp[-1] - window)
    dt = tp[-1] - tp[k0]
    vol = l0 ** dim  # a particle's volume: per metre of width, l0² in 2D
    q_in = (pr["entered_water"][-1] - pr["entered_water"][k0]) * vol / dt
    q_out = (pr["left_water"][-1] - pr["left_water"][k0]) * vol / dt
    lost = acc["water"]["removed"] + sed["removed"]
    metrics = {
        "reached_end_s": metric(summary["physical_time"], end * (1 - 1e-9), upper=False),
        "sediment_balance_exact": metric(float(balance), 0.0),
        "accounting_rows_broken": metric(float(broken), 0.0),
        "discharge_out_vs_in": metric(abs(q_out - q_in) / q_in if q_in > 0 else math.inf, 0.05),
        "particles_lost": metric(float(lost), 0.0),
        # the mean rate over the first third / over the rest (from the means before the
        # marks); a hole that has stopped deepening or fills in again (late ≤ 0) does not
        # pass: the paper's goes on
        "scour_grows_then_slows": metric(early / late if late > 0 else -math.inf, 1.0,
                                         upper=False),
        "hole_off_the_floor_m": metric(float(np.nanmin([r["bed_min"] for r in rows])) - floor,
                                       2 * l0, upper=False),
        "ridge_inside_the_sand_m": metric(
            x1 - float(np.nanmax([r["x_ridge"] for r in rows] + [x0])), 0.0, upper=False),
        "scour_depth_m": at, "scour_depth_mean_m": mean_before,
        "scour_depth_scatter_m": scatter_before, "scour_depth_mean_span_s": span,
        "initial_bed_m": z0, "scour_depth_end_m": float(ds[-1]),
        # the hole below the bed around it: d_s less what the stream took off the whole bed
        "local_scour_depth_m": at_local,
        "x_deepest_end_m": rows[-1]["x_deepest"], "hole_length_end_m": rows[-1]["hole_length"],
        "ridge_height_end_m": rows[-1]["ridge_height"],
        "rate_first_m_s": early, "rate_rest_m_s": late,
        "discharge_window_s": [float(tp[k0]), float(tp[-1])],
        "discharge_in_m2_s": q_in, "discharge_out_m2_s": q_out,
        "sediment": sed, "accounting": acc,
        "wall_time_s": summary["wall_time_s"], "steps": summary["steps"],
        "particle_steps_per_s": summary["particle_steps_per_s"],
        "particles": summary["particles"],
    }
    # reported: what carries the sand over the downstream two thirds of the box in the
    # discharge window (suspended particles or the bed), and what leaves (bulk volume)
    moved = transport(out, case, (x0 + (x1 - x0) / 3, x1), float(tp[k0]))
    moved["sediment_out_m2_s"] = (pr["left_sediment"][-1] - pr["left_sediment"][k0]) * vol / dt
    metrics["sediment_transport"] = moved
    return metrics
