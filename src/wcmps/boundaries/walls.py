"""Wall pressure (method.md §13.2) and the penetration guard (§13.4)."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..case.geometry import segments_of
from ..case.schema import Polyline, Tank, WallBox
from ..kernel import weight
from ..neighbors import pair_vector
from ..particles import DUMMY, FLUID, WALL


@njit(inline="always", cache=True)
def extrapolated_pressure(i, x, p, rho, kind, start, nbr, re, g, dim, box, periodic, is_point, xp):
    """p_w = Σ_f [p_f + ρ_f g·(r_w − r_f)] W_wf / Σ_f W_wf, clipped at 0 (§13.2).

    With ``is_point`` the target is the free point ``xp`` (a probe) rather than particle i;
    the neighbour rows ``start``/``nbr`` then describe that point.
    """
    s = 0.0
    sw = 0.0
    for k in range(start[i], start[i + 1]):
        j = nbr[k]
        if kind[j] != FLUID:
            continue
        if is_point:
            rx = x[j, 0] - xp[0]
            ry = x[j, 1] - xp[1]
            rz = x[j, 2] - xp[2] if dim == 3 else 0.0
        else:
            rx, ry, rz = pair_vector(x, i, j, dim, box, periodic)
        w = weight(np.sqrt(rx * rx + ry * ry + rz * rz), re)
        # r_w − r_f = −r_ij
        s += (p[j] - rho[j] * (g[0] * rx + g[1] * ry + (g[2] * rz if dim == 3 else 0.0))) * w
        sw += w
    if sw <= 0.0:
        return 0.0
    v = s / sw
    return v if v > 0.0 else 0.0


@njit(parallel=True, cache=True)
def wall_pressure_extrapolate(x, p, rho, kind, start, nbr, re, g, dim, box, periodic, boundary):
    xp = np.zeros(3)
    for b in prange(boundary.shape[0]):
        i = boundary[b]
        p[i] = extrapolated_pressure(i, x, p, rho, kind, start, nbr, re, g, dim, box, periodic,
                                     False, xp)


@njit(inline="always", cache=True)
def segment_offset(x, i, segs, k):
    """Particle i minus its nearest point on polyline segment k (rows of ``segments_of``)."""
    dx = segs[k, 2] - segs[k, 0]
    dy = segs[k, 3] - segs[k, 1]
    t = ((x[i, 0] - segs[k, 0]) * dx + (x[i, 1] - segs[k, 1]) * dy) / (dx * dx + dy * dy)
    t = min(max(t, 0.0), 1.0)
    return x[i, 0] - (segs[k, 0] + t * dx), x[i, 1] - (segs[k, 1] + t * dy)


@njit(inline="always", cache=True)
def _reflect_axis(x, u, i, d, plane, sign):
    """Mirror coordinate d of particle i across ``plane``; flip its velocity if inward.

    sign = +1: solid at coordinates below the plane; −1: above it.
    """
    x[i, d] = 2.0 * plane - x[i, d]
    if sign * u[i, d] < 0.0:
        u[i, d] = -u[i, d]


@njit(parallel=True, cache=True)
def penetration_guard(rows, x, u, dim, thick, tanks, tank_open, boxes, segs):
    """Put back the fluid particles of ``rows`` that crossed a wall surface and reflect their
    normal velocity.

    tanks, boxes: (m, 2, 3) lower/upper corners; segs: (m, 5) polyline segments.
    Returns the number of particles put back.
    """
    hits = np.zeros(rows.shape[0], dtype=np.int64)
    for k0 in prange(rows.shape[0]):
        i = rows[k0]
        for t in range(tanks.shape[0]):
            inside_band = True
            for d in range(dim):
                if x[i, d] < tanks[t, 0, d] - thick or x[i, d] > tanks[t, 1, d] + thick:
                    inside_band = False
            if not inside_band:
                continue
            for d in range(dim):
                if x[i, d] < tanks[t, 0, d]:
                    _reflect_axis(x, u, i, d, tanks[t, 0, d], 1.0)
                    hits[k0] += 1
                elif x[i, d] > tanks[t, 1, d] and not (tank_open[t] and d == dim - 1):
                    _reflect_axis(x, u, i, d, tanks[t, 1, d], -1.0)
                    hits[k0] += 1
        for b in range(boxes.shape[0]):
            best = 1e300
            bd = -1
            bs = 0.0
            for d in range(dim):
                lo = x[i, d] - boxes[b, 0, d]
                hi = boxes[b, 1, d] - x[i, d]
                if lo <= 0.0 or hi <= 0.0:
                    bd = -2
                    break
                if lo < best:
                    best, bd, bs = lo, d, -1.0
                if hi < best:
                    best, bd, bs = hi, d, 1.0
            if bd >= 0:
                plane = boxes[b, 0, bd] if bs < 0 else boxes[b, 1, bd]
                _reflect_axis(x, u, i, bd, plane, bs)
                hits[k0] += 1
        if segs.shape[0] > 0:
            best = 1e300
            bk = -1
            for k in range(segs.shape[0]):
                fx, fy = segment_offset(x, i, segs, k)
                dist = fx * fx + fy * fy
                if dist < best:
                    best, bk = dist, k
            k = bk
            dx = segs[k, 2] - segs[k, 0]
            dy = segs[k, 3] - segs[k, 1]
            ln = np.sqrt(dx * dx + dy * dy)
            # Unit normal pointing into the solid.
            nx = segs[k, 4] * dy / ln
            ny = -segs[k, 4] * dx / ln
            depth = (x[i, 0] - segs[k, 0]) * nx + (x[i, 1] - segs[k, 1]) * ny
            if depth > 0.0 and depth < thick and np.sqrt(best) <= depth + 1e-12 * ln:
                x[i, 0] -= 2.0 * depth * nx
                x[i, 1] -= 2.0 * depth * ny
                un = u[i, 0] * nx + u[i, 1] * ny
                if un > 0.0:
                    u[i, 0] -= 2.0 * un * nx
                    u[i, 1] -= 2.0 * un * ny
                hits[k0] += 1
    return hits.sum()


@njit(parallel=True, cache=True)
def _touching(rows, kind, start, nbr, out):
    for k in prange(rows.shape[0]):
        i = rows[k]
        t = False
        for kk in range(start[i], start[i + 1]):
            kj = kind[nbr[kk]]
            t = t or kj == WALL or kj == DUMMY
        out[k] = t


def near_walls(rows, kind, start, nbr) -> np.ndarray:
    """The ``rows`` whose neighbour list holds a wall or dummy particle: the only ones that
    can reach a wall surface before the list's next build (they move less than half its
    skin, and a surface lies half a spacing before its first layer of particles)."""
    out = np.zeros(rows.shape[0], np.bool_)
    _touching(rows, kind, start, nbr, out)
    return rows[out]


class WallGuard:
    """Wall surfaces of a case, as arrays for :func:`penetration_guard`."""

    def __init__(self, walls, dim: int, thickness: float):
        def corners(ws):
            a = np.zeros((len(ws), 2, 3))
            for k, w in enumerate(ws):
                a[k, 0, :dim] = w.min
                a[k, 1, :dim] = w.max
            return a

        tanks = [w for w in walls if isinstance(w, Tank)]
        self.tanks = corners(tanks)
        self.tank_open = np.array([w.open_top for w in tanks], dtype=np.bool_)
        self.boxes = corners([w for w in walls if isinstance(w, WallBox)])
        polys = [segments_of(w) for w in walls if isinstance(w, Polyline)]
        self.segs = np.concatenate(polys) if polys else np.zeros((0, 5))
        self.dim = dim
        self.thickness = thickness
        # Where each wall's surface lies in those arrays, and where it started, for
        # ``shift`` (moving walls).
        self._slot, self._start = {}, {}
        counts = {"tanks": 0, "boxes": 0, "segs": 0}
        for k, w in enumerate(walls):
            name = "segs" if isinstance(w, Polyline) else "tanks" if isinstance(w, Tank) else "boxes"
            size = len(segments_of(w)) if name == "segs" else 1
            self._slot[k] = (name, slice(counts[name], counts[name] + size))
            self._start[k] = getattr(self, name)[self._slot[k][1]].copy()
            counts[name] += size

    def shift(self, k: int, offset: np.ndarray) -> None:
        """Surface of wall ``k`` moved by ``offset`` (3 components) from where it started."""
        name, rows = self._slot[k]
        a = getattr(self, name)
        if name == "segs":
            a[rows, 0:4] = self._start[k][:, 0:4] + np.tile(offset[:2], 2)
        else:
            a[rows] = self._start[k] + offset

    def apply(self, x, u, rows) -> int:
        """The guard on the fluid ``rows`` (``Model.guard_rows``: those near a wall)."""
        return int(penetration_guard(rows, x, u, self.dim, self.thickness, self.tanks,
                                     self.tank_open, self.boxes, self.segs))
