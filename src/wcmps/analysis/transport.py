"""What carries the sediment along a bed: the flux of the sediment particles over a reach,
split between the suspended ones (volume fraction C < 0.5, the blended density of method.md
§3) and the bed (C ≥ 0.5), with the suspended particles' sinking relative to the water
at their heights, from the run's VTK snapshots (docs/validation.md S2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..particles import FLUID, SEDIMENT, WATER
from .profiles import snapshots

DILUTE = 0.5  # §3: below it a sediment particle takes the blended density


def sediment_flux(x: np.ndarray, u: np.ndarray, kind: np.ndarray, phase: np.ndarray,
                  conc: np.ndarray, volume: float, reach: tuple[float, float]) -> dict:
    """Over the sediment particles with reach[0] ≤ x < reach[1]: the flux along x per unit
    width, Σ u_x V / (reach length) (bulk volume, V a particle's volume), of the suspended
    ones and of the bed; the suspended count; their mean vertical velocity and that of the
    water particles in the reach between the suspended ones' lowest and highest (NaN where
    there are none)."""
    up = x.shape[1] - 1
    fluid = (kind == FLUID) & (x[:, 0] >= reach[0]) & (x[:, 0] < reach[1])
    sand = fluid & (phase == SEDIMENT)
    susp = sand & (conc < DILUTE)
    bed = sand & ~susp
    length = reach[1] - reach[0]
    out = {"suspended_flux_m2_s": float(u[susp, 0].sum() * volume / length),
           "bed_flux_m2_s": float(u[bed, 0].sum() * volume / length),
           "suspended_count": int(susp.sum()),
           "suspended_vertical_velocity_m_s": np.nan, "water_vertical_velocity_m_s": np.nan}
    if susp.any():
        z = x[susp, up]
        water = fluid & (phase == WATER) & (x[:, up] >= z.min()) & (x[:, up] <= z.max())
        out["suspended_vertical_velocity_m_s"] = float(u[susp, up].mean())
        if water.any():
            out["water_vertical_velocity_m_s"] = float(u[water, up].mean())
    return out


def transport(out: Path, case, reach: tuple[float, float], since: float) -> dict:
    """``sediment_flux`` averaged over the snapshots of the run in ``out`` from ``since`` on
    (the vertical velocities weighted by the particles counted), with the number of
    snapshots and the suspended particles' sinking relative to the water."""
    from ..output.vtk import read_vtu

    volume = case.particles.l0 ** case.dim
    rows = []
    for t, path in snapshots(out):
        if t < since:
            continue
        pts, data, _ = read_vtu(path)
        rows.append(sediment_flux(pts[:, : case.dim], data["velocity"][:, : case.dim],
                                  data["kind"], data["phase"], data["volume_fraction"],
                                  volume, reach))
    if not rows:
        return {"snapshots": 0}
    n = np.array([r["suspended_count"] for r in rows], float)
    w = np.array([r["suspended_vertical_velocity_m_s"] for r in rows])
    ww = np.array([r["water_vertical_velocity_m_s"] for r in rows])
    ok = n > 0
    sink = float(np.average(w[ok], weights=n[ok])) if ok.any() else np.nan
    water = ww[ok & np.isfinite(ww)]
    res = {"snapshots": len(rows), "since_s": since, "reach_m": list(reach),
           "suspended_flux_m2_s": float(np.mean([r["suspended_flux_m2_s"] for r in rows])),
           "bed_flux_m2_s": float(np.mean([r["bed_flux_m2_s"] for r in rows])),
           "suspended_count_mean": float(n.mean()),
           "suspended_vertical_velocity_m_s": sink,
           "water_vertical_velocity_m_s": float(water.mean()) if len(water) else np.nan}
    res["suspended_sinking_relative_m_s"] = (res["water_vertical_velocity_m_s"]
                                             - res["suspended_vertical_velocity_m_s"])
    return res
