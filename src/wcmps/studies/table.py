"""A study's table: one row per run (its overrides, status, wall time and every scalar of
its summary, metrics and comparison), ``results.csv``, and each metric plotted against each
swept key."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

# the columns every row has, in this order, before the swept keys
HEAD = ("run", "status", "wall_time_s", "message")
# prefixes of the columns drawn against the swept keys
PLOTTED = ("metrics.", "compare.")


def flatten(d, prefix: str = "") -> dict[str, object]:
    """Scalars of nested dicts as dotted keys; lists and None are left out. A metric
    ``{"value": v, ...}`` gives ``name`` = v beside ``name.simulated`` and the others."""
    out: dict[str, object] = {}
    if not isinstance(d, dict):
        return out
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            if "value" in v and not isinstance(v["value"], (dict, list)):
                out[key] = v["value"]
                out |= flatten({kk: vv for kk, vv in v.items() if kk != "value"}, key + ".")
            else:
                out |= flatten(v, key + ".")
        elif isinstance(v, bool) or isinstance(v, (int, float, str)):
            out[key] = v
    return out


def row(name: str, params: dict[str, str], result: dict | None) -> dict[str, object]:
    r: dict[str, object] = {"run": name, "status": "pending", "wall_time_s": None, "message": ""}
    r |= params
    if result is None:
        return r
    r["status"] = result.get("status", "failed")
    r["message"] = result.get("message", "")
    summary = result.get("summary") or {}
    r["wall_time_s"] = summary.get("wall_time_s", result.get("wall_time_s"))
    for section in ("summary", "metrics", "compare"):
        r |= flatten(result.get(section) or {}, section + ".")
    return r


def columns(rows: list[dict], keys: list[str]) -> list[str]:
    cols = list(HEAD) + list(keys)
    for r in rows:
        cols += [c for c in r if c not in cols]
    return cols


def to_csv(rows: list[dict], keys: list[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, columns(rows, keys), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    return buf.getvalue()


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def number(v) -> float | None:
    if isinstance(v, bool) or v is None or v == "":
        return None
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def plotted_metrics(rows: list[dict]) -> list[str]:
    """Numeric metric and comparison columns that differ between the completed runs."""
    done = [r for r in rows if r.get("status") == "completed"]
    out = []
    for c in columns(done, []):
        if not c.startswith(PLOTTED) or c.endswith((".pass", ".tolerance")):
            continue
        vals = [number(r.get(c)) for r in done]
        if all(v is not None for v in vals) and len(set(vals)) > 1:
            out.append(c)
    return out


def plot(rows: list[dict], keys: list[str], folder: Path,
         metrics: list[str] | None = None) -> list[Path]:
    """``folder/<metric>_vs_<key>.png`` for each metric and swept key: one line per
    combination of the other keys' values; a key with values that are not numbers is drawn
    at evenly spaced positions labelled by its values."""
    from ..analysis.plots import plt

    folder.mkdir(parents=True, exist_ok=True)
    done = [r for r in rows if r.get("status") == "completed"]
    paths = []
    for m in metrics if metrics is not None else plotted_metrics(rows):
        for k in keys:
            others = [o for o in keys if o != k]
            groups: dict[tuple, list[dict]] = {}
            for r in done:
                groups.setdefault(tuple(r[o] for o in others), []).append(r)
            texts = sorted({r[k] for r in done},
                           key=lambda s: (number(s) is None, number(s) or 0, s))
            numeric = all(number(t) is not None for t in texts)
            if any(len(rs) > 1 for rs in groups.values()):  # lone points of other lines
                groups = {g: rs for g, rs in groups.items() if len(rs) > 1}
            fig, ax = plt.subplots(figsize=(6, 4))
            for g, rs in sorted(groups.items()):
                rs = sorted(rs, key=lambda r: texts.index(r[k]))
                xs = [number(r[k]) if numeric else texts.index(r[k]) for r in rs]
                ys = [number(r.get(m)) for r in rs]
                label = ", ".join(f"{o.split('.')[-1]} = {v}" for o, v in zip(others, g)) or None
                ax.plot(xs, ys, "o-", label=label)
            if not numeric:
                ax.set_xticks(range(len(texts)), texts)
            ax.set_xlabel(k)
            ax.set_ylabel(m)
            ax.grid(alpha=0.3)
            if others:
                ax.legend(fontsize=8)
            fig.tight_layout()
            path = folder / f"{file_name(m)}_vs_{file_name(k)}.png"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            paths.append(path)
    return paths


def file_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in name)
