"""The runs of a study: ``--grid KEY=V1,V2`` (cartesian product) or ``KEY=LO:HI`` ranges
sampled by a Latin hypercube, each run named after its overrides."""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass, field
from itertools import product

import numpy as np

from ..errors import CaseError

# what the run folders may be called: the rest of a value's text becomes '_'
_UNSAFE = re.compile(r"[^A-Za-z0-9.+\-=]")
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z0-9_]+)+$")


@dataclass
class Axis:
    """One swept key: its values (TOML texts) or its range."""

    key: str
    values: list[str] = field(default_factory=list)
    lo: float | None = None
    hi: float | None = None

    @property
    def is_range(self) -> bool:
        return self.lo is not None


def split_values(text: str) -> list[str]:
    """Values separated by commas outside brackets, braces and quotes, so that an array
    (``[1.0, 0.0]``) or a string with a comma is one value."""
    out, depth, quote, cur, escaped = [], 0, "", [], False
    for ch in text:
        if quote:
            # a TOML basic string ("...") escapes with a backslash; a literal one ('...') not
            if escaped:
                escaped = False
            elif ch == "\\" and quote == '"':
                escaped = True
            elif ch == quote:
                quote = ""
        elif ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def parse_axis(text: str, option: str = "--grid") -> Axis:
    """``section.key=V1,V2,...`` or ``section.key=LO:HI``; a mistake is a CaseError naming
    the option and the text (exit code 2)."""
    if "=" not in text:
        raise CaseError(option, text, "expected KEY=V1,V2,... or KEY=LO:HI, e.g. "
                        "materials.sediment.mu1=0.35,0.38")
    key, rest = (s.strip() for s in text.split("=", 1))
    if not _KEY.match(key):
        raise CaseError(option, text, f"expected a dotted key such as particles.l0, got {key!r}")
    rng = re.fullmatch(r"\s*([^:,\[\]{}'\"]+):([^:,\[\]{}'\"]+)\s*", rest)
    if rng:
        try:
            lo, hi = float(rng.group(1)), float(rng.group(2))
        except ValueError:
            raise CaseError(option, text, "expected a range of two numbers LO:HI") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise CaseError(option, text, "expected finite LO < HI in LO:HI")
        return Axis(key, lo=lo, hi=hi)
    values = split_values(rest)
    if not values or any(v == "" for v in values):
        raise CaseError(option, text, "expected values separated by commas, none empty")
    if len(set(values)) != len(values):
        raise CaseError(option, text, "a value is given twice")
    return Axis(key, values=values)


def parse_axes(texts: list[str], samples: int | None, option: str = "--grid") -> list[Axis]:
    axes = [parse_axis(t, option) for t in texts]
    keys = [a.key for a in axes]
    if len(set(keys)) != len(keys):
        twice = sorted(k for k in keys if keys.count(k) > 1)[0]
        raise CaseError(option, None, f"a key is swept twice: {twice}")
    if not axes:
        raise CaseError(option, None, "expected at least one KEY=V1,V2,... to sweep")
    if samples is None and any(a.is_range for a in axes):
        a = next(a for a in axes if a.is_range)
        raise CaseError(option, f"{a.key}={a.lo:g}:{a.hi:g}", "a range LO:HI is sampled: "
                        "give --samples N (or list the values V1,V2,...)")
    if samples is not None and not all(a.is_range for a in axes):
        a = next(a for a in axes if not a.is_range)
        why = "--samples draws from ranges: " if option == "--grid" else ""
        raise CaseError(option, a.key, why + "expected a range KEY=LO:HI")
    return axes


def latin_hypercube(n: int, dims: int, seed: int) -> np.ndarray:
    """n points in [0, 1)^dims, one in each of n equal slices along every axis."""
    rng = np.random.default_rng(seed)
    u = (rng.random((n, dims)) + np.arange(n)[:, None]) / n
    for d in range(dims):
        u[:, d] = u[rng.permutation(n), d]
    return u


def points(axes: list[Axis], samples: int | None = None, seed: int = 0) -> list[dict[str, str]]:
    """Every run's overrides, ``{key: value text}``, in a fixed order (the same command gives
    the same runs, which is what lets a study resume)."""
    if samples is None:
        return [dict(zip([a.key for a in axes], combo))
                for combo in product(*[a.values for a in axes])]
    u = latin_hypercube(samples, len(axes), seed)
    return [{a.key: repr(float(a.lo + (a.hi - a.lo) * u[i, d])) for d, a in enumerate(axes)}
            for i in range(samples)]


def one_at_a_time(axes: list[Axis], base: dict[str, str]) -> tuple[list[dict[str, str]], list[str]]:
    """The base case, then each key at each of its values with the others at the base's:
    every run's values (all keys) and names (``base``, then the varied key's)."""
    pts, names = [dict(base)], ["base"]
    varied = [{a.key: v} for a in axes for v in a.values if v != base[a.key]]
    for v, name in zip(varied, run_names(varied)):
        pts.append(base | v)
        names.append(name)
    return pts, names


def run_names(runs: list[dict[str, str]]) -> list[str]:
    """Folder names: ``mu1=0.35_l0=0.01`` from the last part of each key; with a hash of
    the full overrides where two runs would share a name or a name would be too long."""
    def plain(r: dict[str, str]) -> str:
        return "_".join(f"{k.split('.')[-1]}={_UNSAFE.sub('_', v)}" for k, v in r.items())

    names = [plain(r) for r in runs]
    for i, r in enumerate(runs):
        if len(names[i]) > 80 or names.count(names[i]) > 1 or not names[i]:
            digest = hashlib.sha256(repr(sorted(r.items())).encode()).hexdigest()[:8]
            names[i] = f"run{i:03d}-{digest}"
    return names
