"""``wcmps converge``: a case at l0, l0/r, l0/r², ... (a sweep of ``particles.l0``), each
metric's observed order of convergence, its Richardson extrapolation and the grid
convergence index (Roache 1998; Celik et al. 2008, J. Fluids Eng. 130:078001).

From the three finest levels f1 (finest), f2, f3 at a constant ratio r: R = (f2 − f1) /
(f3 − f2). 0 < R < 1 is monotonic convergence, with the observed order p = ln(1/R) / ln r,
the extrapolated value f1 + (f1 − f2) / (r^p − 1) and the uncertainty of f1,
GCI = 1.25 |f2 − f1| / (r^p − 1) (the same as a fraction of |f1| is ``gci_fine``).
R < 0 is oscillatory and R ≥ 1 divergent: no order, and the uncertainty is taken as half
the spread of the three. ``power_fit``, the slope of log|f| against log l0 over all levels,
is the order of a metric that is itself an error tending to zero (as the validations'
``*_error*`` metrics are).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..errors import CaseError
from ..output.atomic import atomic_write_text
from . import sweep as sweep_mod
from . import table

SAFETY = 1.25  # Roache's factor of safety for three grids


def richardson(h: list[float], f: list[float]) -> dict:
    """Order, extrapolation and uncertainty of one metric; ``h`` coarse to fine at a
    constant ratio, ``f`` its values."""
    r = h[-2] / h[-1]
    f3, f2, f1 = f[-3], f[-2], f[-1]
    e21, e32 = f2 - f1, f3 - f2
    out: dict = {"values": list(f), "ratio": r}
    nz = [abs(v) for v in f]
    out["power_fit"] = (float(np.polyfit(np.log(h), np.log(nz), 1)[0])
                        if all(v > 0 for v in nz) and len(set(nz)) > 1 else None)
    if e21 == 0.0 and e32 == 0.0:
        return out | {"convergence": "unchanged", "observed_order": None, "richardson": f1,
                      "uncertainty": 0.0, "gci_fine": 0.0}
    if e21 == 0.0:  # the two finest agree: no change left to extrapolate
        return out | {"convergence": "converged", "observed_order": None, "richardson": f1,
                      "uncertainty": 0.0, "gci_fine": 0.0}
    R = e21 / e32 if e32 != 0.0 else math.inf
    if not 0.0 < R < 1.0:
        half = 0.5 * (max(f[-3:]) - min(f[-3:]))
        return out | {"convergence": "oscillatory" if R < 0 else "divergent",
                      "observed_order": None, "richardson": None, "uncertainty": half,
                      "gci_fine": half / abs(f1) if f1 else None}
    p = math.log(1.0 / R) / math.log(r)
    denom = r ** p - 1.0
    unc = SAFETY * abs(e21) / denom
    return out | {"convergence": "monotonic", "observed_order": p,
                  "richardson": f1 + (f1 - f2) / denom, "uncertainty": unc,
                  "gci_fine": unc / abs(f1) if f1 else None}


def _select(rows: list[dict], wanted: list[str] | None) -> list[str]:
    have = table.plotted_metrics(rows)
    if not wanted:
        return have
    every = table.columns(rows, [])
    out = []
    for w in wanted:
        hit = next((c for c in (w, f"metrics.{w}", f"compare.{w}", f"summary.{w}") if c in every),
                   None)
        if hit is None:
            raise CaseError("--metric", w, "not a column of results.csv; the runs' metrics: "
                            + ", ".join(c.split(".", 1)[1] for c in have))
        out.append(hit)
    return out


def converge(case, out, levels: int = 3, ratio: float = 2.0, metrics: list[str] | None = None,
             overrides: list[str] = (), measured=None, scheduler: str | None = None,
             workers: int | None = None, threads_per_run: int = 1, client=None,
             progress=None) -> dict:
    """Python API of ``wcmps converge``; returns the report written to
    ``DIR/converge.json``."""
    from ..case.loader import load_case

    if levels < 3:
        raise CaseError("--levels", None, f"expected at least 3 levels, got {levels}")
    if not ratio > 1.0:
        raise CaseError("--ratio", None, f"expected a refinement ratio above 1, got {ratio:g}")
    out = Path(out)
    base = load_case(case, list(overrides)).particles.l0
    l0s = [base / ratio ** k for k in range(levels)]
    points = [{"particles.l0": repr(h)} for h in l0s]
    study = sweep_mod.plan_study(case, out, points, ["particles.l0"], overrides, measured,
                                 threads_per_run, names=[f"level{k}_l0={h:.6g}"
                                                         for k, h in enumerate(l0s)])
    rows = sweep_mod.execute(study, scheduler, workers, progress, client)
    report = {"case": str(study.case), "l0": l0s, "ratio": ratio,
              "status": [r["status"] for r in rows], "metrics": {}}
    if all(r["status"] == "completed" for r in rows):
        for m in _select(rows, metrics):
            vals = [table.number(r.get(m)) for r in rows]
            if any(v is None for v in vals):
                continue
            report["metrics"][m.split(".", 1)[1] if "." in m else m] = richardson(l0s, vals)
        _plot(out, l0s, report["metrics"])
    atomic_write_text(out / "converge.json", json.dumps(report, indent=2) + "\n")
    return report


def _plot(out: Path, l0s: list[float], metrics: dict) -> None:
    from ..analysis.plots import plt

    folder = out / "plots"
    folder.mkdir(parents=True, exist_ok=True)
    for name, m in metrics.items():
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.plot(l0s, m["values"], "o-", label="wcmps")
        if m["richardson"] is not None:
            ax.errorbar([0.0], [m["richardson"]], yerr=[m["uncertainty"]], fmt="s", capsize=4,
                        label=f"Richardson, p = {m['observed_order']:.2f}")
        ax.set_xlabel("l0 (m)")
        ax.set_ylabel(name)
        ax.set_xlim(left=-0.05 * l0s[0])
        fit = f", power fit {m['power_fit']:.2f}" if m["power_fit"] is not None else ""
        ax.set_title(f"{name}: {m['convergence']}{fit}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(folder / f"convergence_{table.file_name(name)}.png", dpi=110)
        plt.close(fig)
