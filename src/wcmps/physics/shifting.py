"""Particle shifting (``physics.shifting = "fickian"`` [C]; extends method.md §6 with a
step after the corrector).

Each fluid particle moves, after the corrector, down the gradient of the particle
concentration (Fick's law; Lind et al. 2012), by a diffusivity proportional to its own
displacement in the step (Skillen et al. 2013):

    δr_i = −A (r_e/2) |u_i| Δt ∇C_i,    ∇C_i = (1/n0) Σ_j (−W'(r_ij)) (r_j − r_i)/r_ij,

∇C_i the gradient of n_i/n0 with respect to r_i (every neighbour, walls included), A =
``physics.shifting_coefficient`` (2 [C]; Skillen et al. use 1–6 with h, and r_e/2 plays h).
On the square lattice ∇C vanishes, and a particle displaced by ε from its site gets
∇C = 0.26 ε/l0² (r_e = 4 l0): the shift takes back a share 0.52 A of the disorder per l0 the
particle travels, whatever Δt. The particle's velocity is left as it is (no Taylor
correction); positions only, so momentum and kinetic energy are unchanged by the step. The
number density is the one of the new positions (the enhanced scheme's offset stays with the
particle): no correction of n for the shift either.

- **Free surface.** A particle at the surface (Σ W < β n0), or with a fluid neighbour there,
  keeps only the part of δr along the surface: the normal is the direction from its
  neighbours' W-weighted centroid to the particle (Sun et al. 2017 remove the same component;
  the centroid weighs the neighbours differently from ∇C, so a disordered surface still gets
  the tangential part).
- **Water–sediment interface.** A particle with a fluid neighbour of the other phase is not
  shifted: the shift must not carry sand into the water or water into the bed, and the
  interface's own motion is the physics.
- **A resting bed** is not shifted: |u_i| = 0.
- |δr_i| is held at |u_i| Δt at most (a particle moves by at most twice its own advection in a
  step), which the neighbour list's margin counts.
"""

from __future__ import annotations

import math

from numba import njit, prange

from ..kernel import support, weight, weight_slope_over_r
from ..neighbors import pair_vector
from ..particles import FLUID
from ..specialize import by_geometry


# a particle's code for the shift's pair loop: 0 not fluid, else 1 + phase, + 2 at the surface
SURFACE_CODE = 3


@njit(inline="always", cache=True)
def _shift_rows(rows, x, u, kind, phase, nd, noff, start, nbr, re, n0, surface, dim, box,
                periodic, wrap, coef, dt, code, dr):
    # One gather per neighbour for its kind, phase and surface test: the code.
    for i in prange(kind.shape[0]):
        c = 0
        if kind[i] == FLUID:
            c = 1 + phase[i] + (2 if nd[i] - noff[i] < surface else 0)
        code[i] = c
    re2 = re * re
    for k in prange(rows.shape[0]):
        i = rows[k]
        gx = gy = gz = 0.0
        cx = cy = cz = 0.0
        own = phase[i]
        near = code[i] >= SURFACE_CODE
        mixed = False
        for kk in range(start[i], start[i + 1]):
            j = nbr[kk]
            rx, ry, rz = pair_vector(x, i, j, dim, box, periodic, wrap)
            r2, inside = support(rx * rx + ry * ry + rz * rz, re2)
            r = math.sqrt(r2)
            s = weight_slope_over_r(r, re)
            w = weight(r, re)
            gx += s * rx
            gy += s * ry
            gz += s * rz
            cx += w * rx
            cy += w * ry
            cz += w * rz
            cj = code[j]
            near |= inside & (cj >= SURFACE_CODE)
            mixed |= inside & (cj > 0) & (((cj - 1) & 1) != own)
        speed = math.sqrt(u[i, 0] * u[i, 0] + u[i, 1] * u[i, 1]
                          + (u[i, 2] * u[i, 2] if dim == 3 else 0.0))
        d = -coef * 0.5 * re * speed * dt / n0
        sx, sy, sz = d * gx, d * gy, d * gz
        if near:
            c = math.sqrt(cx * cx + cy * cy + cz * cz)
            if c > 0.0:
                nx, ny, nz = cx / c, cy / c, cz / c
                a = sx * nx + sy * ny + sz * nz
                sx, sy, sz = sx - a * nx, sy - a * ny, sz - a * nz
        m = math.sqrt(sx * sx + sy * sy + sz * sz)
        cap = speed * dt
        f = cap / m if m > cap else 1.0
        f = 0.0 if mixed else f
        dr[i, 0] = f * sx
        dr[i, 1] = f * sy
        if dim == 3:
            dr[i, 2] = f * sz


def _shifts(D, WRAP):
    @njit(parallel=True, fastmath=True, cache=True)
    def shifts(rows, x, u, kind, phase, nd, noff, start, nbr, re, n0, surface, dim, box,
               periodic, coef, dt, dr, code):
        """δr of the fluid particles ``rows`` into ``dr`` (module docstring), from the
        positions x and velocities u after the corrector and the neighbours' Σ W = n − o
        of the step (the free surface where it is below ``surface`` = β n0); ``code`` is
        scratch, one uint8 per particle."""
        _shift_rows(rows, x, u, kind, phase, nd, noff, start, nbr, re, n0, surface, D, box,
                    periodic, WRAP, coef, dt, code, dr)
    return shifts


shifts = by_geometry(_shifts)


@njit(parallel=True, cache=True)
def apply_shifts(rows, x, dr, dim):
    for k in prange(rows.shape[0]):
        i = rows[k]
        for d in range(dim):
            x[i, d] += dr[i, d]
