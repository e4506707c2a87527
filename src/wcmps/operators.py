"""MPS operators (method.md §4): per-pair formulas and operator loops over the neighbour list.

The per-pair pieces are ``inline="always"`` functions; the physics sweeps in
``stepping.py`` call them inside fused loops. The stand-alone operator loops below serve
tests, diagnostics and output fields.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .kernel import weight
from .neighbors import NeighborList, pair_vector


@njit(inline="always", cache=True)
def gradient_weight(r2: float, re: float) -> float:
    """W(r)/r², the factor shared by the gradient and divergence operators (§4.1, §4.2)."""
    if r2 <= 0.0:
        return 0.0
    return weight(np.sqrt(r2), re) / r2


@njit(inline="always", cache=True)
def harmonic_mean_and_quotient(a: float, b: float, num: float, den: float):
    """(η_ij = 2 η_i η_j / (η_i + η_j), 0 when both vanish (§4.3); num/den) with a single
    division: the predictor's pair loop, which needs both, is bound by the divider (one
    division instead of two made it 17 % faster). den > 0."""
    s = a + b
    s = s if s > 0.0 else 1.0
    q = 1.0 / (s * den)
    return 2.0 * a * b * den * q, num * s * q


@njit(parallel=True, cache=True)
def gradient(x, f, start, nbr, re, n0, dim, box, periodic):
    """⟨∇f⟩_i = (D/n0) Σ (f_j − f_i) r_ij W_ij / |r_ij|²  (§4.1)."""
    n = x.shape[0]
    out = np.zeros((n, dim))
    for i in prange(n):
        gx = gy = gz = 0.0
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            rx, ry, rz = pair_vector(x, i, j, dim, box, periodic)
            c = (f[j] - f[i]) * gradient_weight(rx * rx + ry * ry + rz * rz, re)
            gx += c * rx
            gy += c * ry
            gz += c * rz
        out[i, 0] = dim / n0 * gx
        out[i, 1] = dim / n0 * gy
        if dim == 3:
            out[i, 2] = dim / n0 * gz
    return out


@njit(inline="always", cache=True)
def add_velocity_gradient(g, ux, uy, uz, w, rx, ry, rz):
    """Add one pair to G[a, b] = ⟨∂u_b/∂x_a⟩ held as a 9-tuple (row-major); (ux, uy, uz) is
    u_j − u_i and w the factor (D/n0) W/r² (§4.4). Tuples stay in registers."""
    g00, g01, g02, g10, g11, g12, g20, g21, g22 = g
    ax, ay, az = ux * w, uy * w, uz * w
    return (g00 + rx * ax, g01 + rx * ay, g02 + rx * az,
            g10 + ry * ax, g11 + ry * ay, g12 + ry * az,
            g20 + rz * ax, g21 + rz * ay, g22 + rz * az)


@njit(inline="always", cache=True)
def wall_frame(frame, i):
    """Row i of the frames of boundaries/wall_velocity.py, read once before a pair loop."""
    return frame[i, 0], frame[i, 1], frame[i, 2], frame[i, 3]


@njit(inline="always", cache=True)
def wall_factor(fr, rx, ry, rz):
    """β_ij of a wall neighbour j from particle i's frame ``fr`` (``wall_frame``), r_ij =
    (rx, ry, rz) = r_j − r_i; never negative (a wall particle seen in front of the surface,
    at a corner, adds no velocity of its own)."""
    a, mx, my, mz = fr
    b = a - (rx * mx + ry * my + rz * mz)
    return b if b > 0.0 else 0.0


@njit(inline="always", cache=True)
def pair_velocity_difference(u, i, j, kind, dim, mirror, beta):
    """u_j − u_i; a boundary neighbour carries its own velocity (stored in u) with the
    difference scaled by ``beta`` (β_ij of boundaries/wall_velocity.py, 1 for the imposed
    velocity), or with ``mirror`` the no-slip mirror −u_i."""
    # Selects, not branches, so that the loops calling it stay branch-free (kernel.support):
    # u_j is loaded whatever the choice. Loaded only in one arm, the load itself becomes
    # conditional and the compiler does not vectorize the loop (the material sweep ran at
    # 6.4 ns a pair that way, 3.8 ns with this).
    boundary = kind[j] != 0
    wall = mirror & boundary
    b = beta if boundary else 1.0
    dx = (u[j, 0] - u[i, 0]) * b
    dy = (u[j, 1] - u[i, 1]) * b
    ux = -2.0 * u[i, 0] if wall else dx
    uy = -2.0 * u[i, 1] if wall else dy
    if dim == 3:
        dz = (u[j, 2] - u[i, 2]) * b
        return ux, uy, (-2.0 * u[i, 2] if wall else dz)
    return ux, uy, 0.0


ZERO9 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
ZERO6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
# The corrected gradient is applied where M's smallest eigenvalue is at least this: a full
# support, the neighbours at most slid or squeezed (disordered bulk: 0.92 and above); the two
# rows under a free surface (0.5 and 0.85 on a lattice) keep the operator as written, where
# M's inverse would amplify a one-sided sum.
MOMENT_MIN = 0.9


@njit(inline="always", cache=True)
def add_moment(m, w, rx, ry, rz):
    """Add one pair to the moment matrix M = (D/n0) Σ r_ij ⊗ r_ij W_ij/|r_ij|² held as
    (m00, m01, m02, m11, m12, m22); w is the factor (D/n0) W/r² (§4.4 [C])."""
    m00, m01, m02, m11, m12, m22 = m
    ax, ay, az = rx * w, ry * w, rz * w
    return (m00 + rx * ax, m01 + rx * ay, m02 + rx * az, m11 + ry * ay, m12 + ry * az,
            m22 + rz * az)


@njit(inline="always", cache=True)
def renormalised(g, m, dim):
    """M⁻¹ G, the velocity gradient exact for a linear field in any arrangement of the
    neighbours (Randles & Libersky 1996; the corrected MPS gradient of Khayyer & Gotoh), where
    M's smallest eigenvalue is at least ``MOMENT_MIN``; G unchanged elsewhere. G[a, b] =
    Σ r_a Δu_b (…), M as ``add_moment`` sums it; in 2D m02 = m12 = 0 and m22 is taken as
    1."""
    m00, m01, m02, m11, m12, m22 = m
    if dim == 2:
        m02, m12, m22 = 0.0, 0.0, 1.0
        h = 0.5 * (m00 - m11)
        low = 0.5 * (m00 + m11) - math.sqrt(h * h + m01 * m01)
    else:  # the symmetric 3 × 3 eigenvalue in closed form (Smith 1961)
        t = (m00 + m11 + m22) / 3.0
        off = m01 * m01 + m02 * m02 + m12 * m12
        d0, d1, d2 = m00 - t, m11 - t, m22 - t
        s = math.sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * off) / 6.0)
        if s > 0.0:
            det = (d0 * (d1 * d2 - m12 * m12) - m01 * (m01 * d2 - m12 * m02)
                   + m02 * (m01 * m12 - d1 * m02))
            r = min(1.0, max(-1.0, 0.5 * det / (s * s * s)))
            low = t + 2.0 * s * math.cos(math.acos(r) / 3.0 + 2.0 * math.pi / 3.0)
        else:
            low = t
    if low < MOMENT_MIN:
        return g
    # the inverse of the symmetric M by cofactors
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    q = 1.0 / (m00 * c00 + m01 * c01 + m02 * c02)
    g00, g01, g02, g10, g11, g12, g20, g21, g22 = g
    i00, i01, i02, i11, i12, i22 = c00 * q, c01 * q, c02 * q, c11 * q, c12 * q, c22 * q
    return (i00 * g00 + i01 * g10 + i02 * g20, i00 * g01 + i01 * g11 + i02 * g21,
            i00 * g02 + i01 * g12 + i02 * g22,
            i01 * g00 + i11 * g10 + i12 * g20, i01 * g01 + i11 * g11 + i12 * g21,
            i01 * g02 + i11 * g12 + i12 * g22,
            i02 * g00 + i12 * g10 + i22 * g20, i02 * g01 + i12 * g11 + i22 * g21,
            i02 * g02 + i12 * g12 + i22 * g22)


@njit(inline="always", cache=True)
def _velocity_gradient_at(i, x, u, kind, start, nbr, re, n0, dim, box, periodic, mirror):
    """G of particle i as a 9-tuple (§4.4)."""
    g = ZERO9
    c = dim / n0
    for k in range(start[i], start[i + 1]):
        j = nbr[k]
        rx, ry, rz = pair_vector(x, i, j, dim, box, periodic)
        w = gradient_weight(rx * rx + ry * ry + rz * rz, re) * c
        ux, uy, uz = pair_velocity_difference(u, i, j, kind, dim, mirror, 1.0)
        g = add_velocity_gradient(g, ux, uy, uz, w, rx, ry, rz)
    return g


@njit(parallel=True, cache=True)
def velocity_gradient(x, u, kind, start, nbr, re, n0, dim, box, periodic, mirror):
    """The velocity gradient tensor of every particle, (n, dim, dim) (§4.4)."""
    n = x.shape[0]
    out = np.zeros((n, dim, dim))
    for i in prange(n):
        g = _velocity_gradient_at(i, x, u, kind, start, nbr, re, n0, dim, box, periodic, mirror)
        for a in range(dim):
            for b in range(dim):
                out[i, a, b] = g[3 * a + b]
    return out


@njit(parallel=True, cache=True)
def divergence(x, F, start, nbr, re, n0, dim, box, periodic):
    """⟨∇·F⟩_i = (D/n0) Σ (F_j − F_i)·r_ij W_ij / |r_ij|²  (§4.2)."""
    n = x.shape[0]
    out = np.zeros(n)
    for i in prange(n):
        s = 0.0
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            rx, ry, rz = pair_vector(x, i, j, dim, box, periodic)
            dot = (F[j, 0] - F[i, 0]) * rx + (F[j, 1] - F[i, 1]) * ry
            if dim == 3:
                dot += (F[j, 2] - F[i, 2]) * rz
            s += dot * gradient_weight(rx * rx + ry * ry + rz * rz, re)
        out[i] = dim / n0 * s
    return out


@njit(parallel=True, cache=True)
def laplacian(x, f, start, nbr, re, n0, lam, dim, box, periodic):
    """⟨∇²f⟩_i = (2D/(λ n0)) Σ (f_j − f_i) W_ij  (§4.3)."""
    n = x.shape[0]
    out = np.zeros(n)
    for i in prange(n):
        s = 0.0
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            rx, ry, rz = pair_vector(x, i, j, dim, box, periodic)
            s += (f[j] - f[i]) * weight(np.sqrt(rx * rx + ry * ry + rz * rz), re)
        out[i] = 2.0 * dim / (lam * n0) * s
    return out


@njit(parallel=True, cache=True)
def number_density(x, start, nbr, re, dim, box, periodic):
    """n_i = Σ_{j≠i} W(|r_ij|) over the listed neighbours (§2)."""
    n = x.shape[0]
    out = np.zeros(n)
    for i in prange(n):
        s = 0.0
        for k in range(start[i], start[i + 1]):
            rx, ry, rz = pair_vector(x, i, nbr[k], dim, box, periodic)
            s += weight(np.sqrt(rx * rx + ry * ry + rz * rz), re)
        out[i] = s
    return out


def mutual_number_density(x, grid, re: float) -> np.ndarray:
    """n_i of a set of particles among themselves alone (e.g. the boundary particles' own
    share), from a throw-away list in which all count as "fluid" so that they see each other."""
    nl = NeighborList(grid, re, 0.0)
    nl.build(x, np.zeros(len(x), np.uint8))
    return number_density(x, nl.start, nl.nbr, re, grid.dim, grid.box, grid.periodic)


@njit(inline="always", cache=True)
def strain_magnitude(g, dim, deviatoric):
    """|E| = sqrt(½ E:E), E = ½(G + Gᵀ), G a 9-tuple; with ``deviatoric`` E − (tr E / D) I
    (§7). In 2D the out-of-plane entries are zero."""
    g00, g01, g02, g10, g11, g12, g20, g21, g22 = g
    tr = (g00 + g11 + g22) / dim if deviatoric else 0.0
    e00, e11, e22 = g00 - tr, g11 - tr, (g22 - tr if dim == 3 else 0.0)
    e01, e02, e12 = 0.5 * (g01 + g10), 0.5 * (g02 + g20), 0.5 * (g12 + g21)
    s = e00 * e00 + e11 * e11 + e22 * e22 + 2.0 * (e01 * e01 + e02 * e02 + e12 * e12)
    return np.sqrt(0.5 * s)


@njit(parallel=True, cache=True)
def strain_rate_magnitude(x, u, kind, start, nbr, re, n0, dim, box, periodic, mirror, out):
    """|E| = sqrt(½ E:E), E = ½(∇u + ∇uᵀ) from the gradient operator (§4.4, §7).

    Wall and dummy neighbours enter with their imposed velocity (0), or with ``mirror`` the
    no-slip mirror −u_i of the fluid particle, which keeps the wall shear rate from being
    halved. In 2D the out-of-plane terms are absent. Written for fluid particles only.
    """
    n = x.shape[0]
    for i in prange(n):
        if kind[i] != 0:
            out[i] = 0.0
            continue
        g = _velocity_gradient_at(i, x, u, kind, start, nbr, re, n0, dim, box, periodic, mirror)
        out[i] = strain_magnitude(g, dim, False)
