"""The scour hole of a bed profile and its growth in time (cases.md S2): the largest scour
depth d_s below the initial bed, where it is, the hole's length, its depth below the bed
around it (d_s less the stream's lowering of the whole bed) and the deposit ridge
downstream, from the run's VTK snapshots."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from .plots import plt  # matplotlib without a display
from .profiles import profiles, snapshots

COLUMNS = ("time", "scour_depth", "x_deepest", "hole_length", "ridge_height", "x_ridge",
           "bed_min", "local_depth", "free_surface_at_deepest")


def hole(xb: np.ndarray, zb: np.ndarray, z0: float, reach: tuple[float, float],
         tol: float) -> dict:
    """The hole of the bed (xb, zb), initially flat at z0, within ``reach``: d_s = z0 − the
    lowest bed; the hole the stretch around the deepest point that lies more than ``tol``
    below the bed around it (its length; the bed's resolution is about l0, so ``tol`` is a
    fraction of it), the bed around it being z0 or, where the stream has lowered the whole
    bed, the median of the bed's downstream half; the local depth the hole's below that bed;
    the ridge the highest bed above z0 downstream of the hole, 0 without one."""
    sel = (xb >= reach[0]) & (xb <= reach[1])
    xs, zs = xb[sel], zb[sel]
    if len(xs) == 0:
        return dict.fromkeys(COLUMNS[1:8], math.nan)
    k = int(np.argmin(zs))
    far = xs >= 0.5 * (reach[0] + reach[1])
    around = min(z0, float(np.median(zs[far]))) if far.any() else z0
    below = zs < around - tol
    lo = hi = k
    while lo > 0 and below[lo - 1]:
        lo -= 1
    while hi < len(xs) - 1 and below[hi + 1]:
        hi += 1
    depth = max(0.0, z0 - float(zs[k]))
    length = float(xs[hi] - xs[lo]) if below[k] else 0.0
    after = slice(hi + 1, None)
    if len(zs[after]) and zs[after].max() > z0:
        j = hi + 1 + int(np.argmax(zs[after]))
        ridge, x_ridge = float(zs[j] - z0), float(xs[j])
    else:
        ridge, x_ridge = 0.0, math.nan
    return {"scour_depth": depth, "x_deepest": float(xs[k]), "hole_length": length,
            "ridge_height": ridge, "x_ridge": x_ridge, "bed_min": float(zs[k]),
            "local_depth": max(0.0, around - float(zs[k]))}


def nearest(t: np.ndarray, tm: float) -> int:
    """The sample of ``t`` nearest ``tm`` (snapshots fall a step after their nominal times)."""
    return int(np.argmin(np.abs(t - tm)))


def scour_series(out: Path, case, reach: tuple[float, float],
                 every: float = 0.5) -> tuple[float, list[dict]]:
    """The initial bed level z0 and the hole (``hole``) in each snapshot of the run
    ``every`` seconds apart (the snapshots nearest to 0, every, 2 every, ...), with the free
    surface over the deepest point. z0 is the median of the first snapshot's bed over
    ``reach``: the bed is found the same way at every time (the top grains with C > 0.5,
    which at the bed's surface may leave out its top row), so the depths are not offset."""
    from ..output.vtk import read_vtu

    l0 = case.particles.l0
    rows, z0 = [], None
    snaps = snapshots(out)
    times = np.array([t for t, _ in snaps])
    picked: list[int] = []
    for target in np.arange(0.0, times.max() + 0.5 * every, every) if len(snaps) else []:
        k = nearest(times, target)
        if abs(times[k] - target) <= 0.5 * every and k not in picked:
            picked.append(k)
    for k in picked:
        t, path = snaps[k]
        pts, data, _ = read_vtu(path)
        prof = profiles(pts[:, : case.dim], data["kind"], data["phase"],
                        data["number_density"], l0, None, data.get("volume_fraction"))
        if "bed" not in prof:
            continue
        if z0 is None:
            xb, zb = prof["bed"]
            z0 = float(np.median(zb[(xb >= reach[0]) & (xb <= reach[1])]))
        row = {"time": t} | hole(*prof["bed"], z0, reach, 0.5 * l0)
        fs = prof.get("free_surface")
        row["free_surface_at_deepest"] = (float(np.interp(row["x_deepest"], *fs))
                                          if fs is not None else math.nan)
        rows.append(row)
    return (math.nan if z0 is None else z0), rows


def write_scour_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([f"{r[c]:.6g}" for c in COLUMNS])


def plot_scour(path: Path, rows: list[dict], title: str) -> None:
    t = np.array([r["time"] for r in rows])
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot(t, [r["scour_depth"] for r in rows], "-", label="largest scour depth d_s")
    ax[0].plot(t, [r["local_depth"] for r in rows], "-.", label="below the bed around it")
    ax[0].plot(t, [r["ridge_height"] for r in rows], "--", label="ridge height")
    ax[0].set_xlabel("t (s)"), ax[0].set_ylabel("m"), ax[0].legend()
    ax[1].plot(t, [r["x_deepest"] for r in rows], "-", label="x of the deepest point")
    ax[1].plot(t, [r["hole_length"] for r in rows], "--", label="hole length")
    ax[1].set_xlabel("t (s)"), ax[1].set_ylabel("m"), ax[1].legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
