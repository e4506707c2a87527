"""Free-surface and bed profiles along x, and their comparison with measurements (§16)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..errors import CaseError
from ..particles import FLUID, SEDIMENT
from .metrics import nrmse

INTERFACES = ("free_surface", "bed")


def profiles(x: np.ndarray, kind: np.ndarray, phase: np.ndarray, nd_over_n0: np.ndarray,
             l0: float, width: float | None = None,
             conc: np.ndarray | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Elevation of the free surface and of the bed in columns ``width`` wide (default 2 l0).

    Free surface: the top of the fluid in the column, ignoring spray (particles with
    n < 0.5 n0), + l0/2. Bed: the top sediment particle with volume fraction C > 0.5 (the bed
    surface of method.md §8.2; suspended grains do not count) + l0/2; absent without sediment.
    """
    width = 2 * l0 if width is None else width
    f = kind == FLUID
    dense = np.ones(len(kind), bool) if conc is None else conc > 0.5
    out = {}
    for name, sel in (("free_surface", f & (nd_over_n0 >= 0.5)),
                      ("bed", f & (phase == SEDIMENT) & dense)):
        if not sel.any():
            continue
        xs, zs = x[sel, 0], x[sel, -1]
        edges = np.arange(xs.min() - 1e-12, xs.max() + width, width)
        k = np.digitize(xs, edges) - 1
        top = np.full(len(edges) - 1, -np.inf)
        np.maximum.at(top, k, zs)
        keep = np.isfinite(top)
        centres = 0.5 * (edges[:-1] + edges[1:])
        out[name] = (centres[keep], top[keep] + 0.5 * l0)
    return out


def write_profiles_csv(path: Path, rows: list[tuple[float, float, float, str]]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", "x", "elevation", "interface"])
        for r in rows:
            w.writerow([f"{r[0]:.9g}", f"{r[1]:.9g}", f"{r[2]:.9g}", r[3]])


def read_profiles_csv(path: Path) -> dict[tuple[float, str], tuple[np.ndarray, np.ndarray]]:
    """Profiles keyed by (time, interface); a malformed file is a CaseError naming the line."""
    groups: dict[tuple[float, str], list[tuple[float, float]]] = {}
    try:
        fh = open(path, newline="")
    except OSError as e:
        raise CaseError(str(path), None, f"cannot read the file ({e.strerror})") from None
    with fh:
        reader = csv.DictReader(fh)
        need = {"time", "x", "elevation", "interface"}
        if reader.fieldnames is None or not need <= set(reader.fieldnames):
            raise CaseError(str(path), "header", f"expected the columns {sorted(need)}, got "
                            f"{reader.fieldnames}")
        for line, row in enumerate(reader, start=2):
            if row["interface"] not in INTERFACES:
                raise CaseError(str(path), f"line {line}: interface",
                                f"expected one of {list(INTERFACES)}, got {row['interface']!r}")
            try:
                t, xv, z = float(row["time"]), float(row["x"]), float(row["elevation"])
            except (TypeError, ValueError):
                raise CaseError(str(path), f"line {line}", "expected numbers in time, x and "
                                f"elevation, got {[row['time'], row['x'], row['elevation']]}") from None
            groups.setdefault((t, row["interface"]), []).append((xv, z))
    if not groups:
        raise CaseError(str(path), None, "expected at least one profile row")
    out = {}
    for key, pts in groups.items():
        a = np.asarray(sorted(pts))
        out[key] = (a[:, 0], a[:, 1])
    return out


def compare(simulated: dict, measured: dict, time_tolerance: float) -> list[dict]:
    """NRMSE per measured (time, interface), the simulated profile interpolated at the
    measured x (only inside its x range)."""
    results = []
    sim_times = sorted({t for t, _ in simulated})
    for (t, iface), (xm, zm) in sorted(measured.items()):
        ts = min(sim_times, key=lambda s: abs(s - t)) if sim_times else None
        if ts is None or abs(ts - t) > time_tolerance or (ts, iface) not in simulated:
            results.append({"time": t, "interface": iface, "nrmse": None,
                            "reason": "no simulated profile at this time"})
            continue
        xs, zs = simulated[(ts, iface)]
        inside = (xm >= xs.min()) & (xm <= xs.max())
        zp = np.interp(xm[inside], xs, zs)
        results.append({"time": t, "simulated_time": ts, "interface": iface,
                        "points": int(inside.sum()), "nrmse": nrmse(zm[inside], zp)})
    return results


def write_comparison(out: Path, simulated: dict, measured_file: Path,
                     time_tolerance: float = 1e-6) -> list[dict]:
    """``compare`` against the profiles in ``measured_file``: ``out/compare.json`` and one
    overlay plot per measured (time, interface), ``out/compare_<interface>_t<time>.png``."""
    import json

    from ..output.atomic import atomic_write_text
    from .plots import overlay

    meas = read_profiles_csv(measured_file)
    results = compare(simulated, meas, time_tolerance)
    atomic_write_text(out / "compare.json", json.dumps({"measured": str(measured_file),
                                                        "results": results}, indent=2) + "\n")
    for r in results:
        if r["nrmse"] is None:
            continue
        t, iface = r["time"], r["interface"]
        (xm, zm), (xs, zs) = meas[(t, iface)], simulated[(r["simulated_time"], iface)]
        overlay(out / f"compare_{iface}_t{t:g}.png", f"{iface}, t = {t:g} s: NRMSE "
                f"{100 * r['nrmse']:.1f} %", "x (m)", "elevation (m)",
                [{"x": xs, "y": zs, "label": "wcmps"},
                 {"x": xm, "y": zm, "label": "measured", "style": "o"}])
    return results


def snapshots(out: Path) -> list[tuple[float, Path]]:
    """(time, file) of the VTK snapshots a run listed in its ``particles.pvd``."""
    import xml.etree.ElementTree as ET

    pvd = Path(out) / "particles.pvd"
    if not pvd.exists():
        raise CaseError(str(pvd), None, "not found: the run wrote no VTK snapshots "
                        "(set output.vtk_interval)")
    return [(float(d.get("timestep")), Path(out) / d.get("file"))
            for d in ET.parse(pvd).getroot().iter("DataSet")]


def snapshot_at(out: Path, t: float, tolerance: float) -> tuple[float, Path]:
    ts, path = min(snapshots(out), key=lambda s: abs(s[0] - t))
    if abs(ts - t) > tolerance:
        raise CaseError("--times", None, f"no snapshot within {tolerance:.3g} s of t = {t:g} "
                        f"(nearest {ts:g})")
    return ts, path


def read_snapshot_at(out: Path, case, t: float):
    """(time, points, point data) of the run's snapshot nearest t, within half its interval."""
    from ..output.vtk import read_vtu

    ts, path = snapshot_at(out, t, 0.5 * (case.output.vtk_interval or 0.0) + 1e-9)
    pts, data, _ = read_vtu(path)
    return ts, path, pts, data


def run_profiles(out: Path, case, times: list[float], width: float | None = None):
    """Profiles of a run at ``times`` from its snapshots: CSV rows and plot series."""
    rows, series = [], []
    for t in times:
        _, _, pts, data = read_snapshot_at(out, case, t)
        prof = profiles(pts[:, : case.dim], data["kind"], data["phase"], data["number_density"],
                        case.particles.l0, width, data.get("volume_fraction"))
        for iface, (xs, zs) in prof.items():
            rows += [(t, xv, zv, iface) for xv, zv in zip(xs, zs)]
            series.append({"x": xs, "y": zs, "label": f"{iface}, t = {t:g} s"})
    return rows, series
