"""Log-law wall shear stress for wall-adjacent water particles (method.md §13.5) [C].

At the spacings particle methods can afford the wall boundary layer is far thinner than l0,
so the no-slip wall's viscous term (η_ij = 2 η_i at a wall, §4.3) gives far less friction than
the real wall: ν u/(l0/2) against ρ u_*² with u_* from the law of the wall. With
``physics.wall_law`` set, water particles within l0 of a wall surface get the wall shear
stress ρ u_*² instead of their wall viscous terms:

    rough:  u_t/u_* = (1/κ) ln(30 y/k_s),      smooth:  u_t/u_* = (1/κ) ln(9.8 y u_*/ν),

κ = 0.41, y the distance to the wall surface and u_t the tangential speed relative to the
(resting) wall. Below y+ = y u_*/ν ≈ 11.5, where the smooth law meets the viscous sublayer
u_t/u_* = y+, the sublayer's u_*² = ν u_t/y is used, so u_* is continuous in u_t. The rough
law's logarithm is held at ≥ 1 (y ≥ e k_s/30) so that u_* stays finite for grains larger
than the first layer's height.

A particle stands for a volume l0^D whose face on the wall is l0^(D−1): the stress gives it
the acceleration −(u_*²/l0) t̂ (density cancels), applied explicitly with the predictor's
u^k and limited so that it never reverses u_t within a step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..kernel import support, weight
from ..neighbors import pair_vector
from ..particles import FLUID, WATER
from .walls import segment_offset

KAPPA = 0.41
E_SMOOTH = 9.8


def _sublayer_edge() -> float:
    """y+ where u_t/u_* = y+ meets (1/κ) ln(E y+): the switch of the smooth law."""
    y = 11.0
    for _ in range(60):
        y = math.log(E_SMOOTH * y) / KAPPA
    return y


Y_SUBLAYER = _sublayer_edge()


@njit(cache=True)
def friction_velocity(ut, y, nu, rough, ks):
    """u_* from the tangential speed ut at distance y from the wall (module docstring)."""
    if ut <= 0.0:
        return 0.0
    if rough:
        return KAPPA * ut / max(math.log(30.0 * y / ks), 1.0)
    s = math.sqrt(nu * ut / y)
    if y * s / nu <= Y_SUBLAYER:
        return s
    # Fixed point of s = κ u_t / ln(E y s/ν); it contracts by about 1/ln(E y+) < 0.22 a turn.
    for _ in range(30):
        s_new = KAPPA * ut / math.log(E_SMOOTH * y * s / nu)
        if abs(s_new - s) <= 1e-12 * s_new:
            return s_new
        s = s_new
    return s


@njit(inline="always", cache=True)
def _axis(d, s):
    return (s if d == 0 else 0.0), (s if d == 1 else 0.0), (s if d == 2 else 0.0)


@njit(inline="always", cache=True)
def nearest_surface(x, i, dim, tanks, tank_open, boxes, segs):
    """(distance, unit normal into the fluid) of the wall surface nearest to particle i:
    the inner faces of tanks it is in, the outer faces of solid boxes, polyline segments
    seen from their fluid side. Distance inf where there is none."""
    best = np.inf
    nx = ny = nz = 0.0
    for t in range(tanks.shape[0]):
        inside = True
        for d in range(dim):
            if x[i, d] < tanks[t, 0, d] or x[i, d] > tanks[t, 1, d]:
                inside = False
        if not inside:
            continue
        for d in range(dim):
            lo = x[i, d] - tanks[t, 0, d]
            hi = tanks[t, 1, d] - x[i, d]
            if hi < lo and not (tank_open[t] and d == dim - 1):
                lo, s = hi, -1.0
            else:
                s = 1.0
            if lo < best:
                best = lo
                nx, ny, nz = _axis(d, s)
    for b in range(boxes.shape[0]):
        qx = x[i, 0] - min(max(x[i, 0], boxes[b, 0, 0]), boxes[b, 1, 0])
        qy = x[i, 1] - min(max(x[i, 1], boxes[b, 0, 1]), boxes[b, 1, 1])
        qz = x[i, 2] - min(max(x[i, 2], boxes[b, 0, 2]), boxes[b, 1, 2]) if dim == 3 else 0.0
        dist = math.sqrt(qx * qx + qy * qy + qz * qz)
        if 0.0 < dist < best:
            best = dist
            nx, ny, nz = qx / dist, qy / dist, qz / dist
    for k in range(segs.shape[0]):
        dx = segs[k, 2] - segs[k, 0]
        dy = segs[k, 3] - segs[k, 1]
        # segs[k, 4] orients the normal into the solid: fluid side where it is negative.
        if ((x[i, 0] - segs[k, 0]) * dy - (x[i, 1] - segs[k, 1]) * dx) * segs[k, 4] > 0.0:
            continue
        fx, fy = segment_offset(x, i, segs, k)
        dist = math.sqrt(fx * fx + fy * fy)
        if 0.0 < dist < best:
            best = dist
            nx, ny, nz = fx / dist, fy / dist, 0.0
    return best, nx, ny, nz


@njit(parallel=True, cache=True)
def apply_wall_law(x, u, rho, eta, kind, phase, start, nbr, re, n0, lam, dim, box, periodic,
                   dt, wall_visc, l0, nu, rough, ks, tanks, tank_open, boxes, segs, xs, us):
    """Replace the predictor's wall viscous terms of water particles within l0 of a wall by
    the log-law stress (module docstring); corrects u* and x* in place. Returns how many
    particles it acted on."""
    n = x.shape[0]
    re2 = re * re
    cv = 2.0 * dim / (lam * n0)
    hits = np.zeros(n, dtype=np.int64)
    for i in prange(n):
        if kind[i] != FLUID or phase[i] != WATER:
            continue
        y, nx, ny, nz = nearest_surface(x, i, dim, tanks, tank_open, boxes, segs)
        if not y < l0:
            continue
        # [C] On the surface itself (y = 0: the guard puts particles back onto it) the laws
        # divide by y; as y → 0 their stress removes the whole tangential speed in one step
        # (the cap below), which y = 1e-6 l0 reaches as well without the division by zero.
        y = max(y, 1e-6 * l0)
        hits[i] = 1
        # The wall viscous terms exactly as the predictor added them (stepping._predictor_rows).
        eta_wall = wall_visc * eta[i]
        vx = vy = vz = 0.0
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            if kind[j] == FLUID:
                continue
            rx, ry, rz = pair_vector(x, i, j, dim, box, periodic)
            r2, inside = support(rx * rx + ry * ry + rz * rz, re2)
            c = eta_wall * weight(math.sqrt(r2), re)
            vx += c * (u[j, 0] - u[i, 0])
            vy += c * (u[j, 1] - u[i, 1])
            if dim == 3:
                vz += c * (u[j, 2] - u[i, 2])
        f = dt * cv / rho[i]
        dux, duy, duz = -f * vx, -f * vy, -f * vz
        un = u[i, 0] * nx + u[i, 1] * ny + (u[i, 2] * nz if dim == 3 else 0.0)
        tx, ty = u[i, 0] - un * nx, u[i, 1] - un * ny
        tz = u[i, 2] - un * nz if dim == 3 else 0.0
        ut = math.sqrt(tx * tx + ty * ty + tz * tz)
        if ut > 0.0:
            s = friction_velocity(ut, y, nu, rough, ks)
            dec = min(dt * s * s / l0, ut) / ut
            dux -= dec * tx
            duy -= dec * ty
            duz -= dec * tz
        us[i, 0] += dux
        us[i, 1] += duy
        xs[i, 0] += dt * dux
        xs[i, 1] += dt * duy
        if dim == 3:
            us[i, 2] += duz
            xs[i, 2] += dt * duz
    return hits.sum()


class WallLaw:
    """The case's wall law (``physics.wall_law``), on the wall surfaces of a ``WallGuard``."""

    def __init__(self, kind: str, roughness: float, nu: float, l0: float, guard):
        self.rough = kind == "rough"
        self.ks = roughness
        self.nu = nu
        self.l0 = l0
        self.guard = guard

    def apply(self, m, dt: float) -> int:
        """Correct m.us, m.xs after the predictor (method.md §6 step 3, §13.5)."""
        P, g, w = m.particles, m.grid, self.guard
        return int(apply_wall_law(P.x, P.u, P.rho, P.eta, P.kind, P.phase, m.nlist.start,
                                  m.nlist.nbr, m.re, m.n0, m.lattice.lam, m.dim, g.box,
                                  g.periodic, dt, m.wall_visc, self.l0, self.nu, self.rough,
                                  self.ks, w.tanks, w.tank_open, w.boxes, w.segs, m.xs, m.us))
