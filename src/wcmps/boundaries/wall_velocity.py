"""The velocity a wall neighbour carries in the viscous term and the strain rate (method.md
§4.3, §4.4, §13.3), as a factor β_ij on the velocity difference (u_j − u_i), u_j the wall's
own velocity:

- imposed (§4.4): β = 1 in the strain rate; the viscous term's β = ``wall_viscosity`` (2, the
  infinitely viscous wall of §4.3);
- [C] ``physics.wall_velocity = "extrapolated"`` (Morris, Fox & Zhu 1997): wall particle j
  carries the fluid velocity continued linearly through the wall velocity at the surface,
  u_j = u_w − (d_j/d_i)(u_i − u_w), d_i and d_j the distances of i and j from the surface, so
  that β_ij = 1 + d_j/d_i = (r_i − r_j)·n_i/d_i with n_i the unit normal into the fluid of the
  surface nearest to i. The gradient operator then sees the linear profile of the flow next
  to the wall whatever the wall's depth, where the imposed velocity halves the shear rate of
  the first row and more at the rows behind it. The viscous term gets η_ij = β_ij η_i.

Extrapolated, the sweeps get one row per particle, ``frame[i] = (a_i, n_i/d_i)``, and evaluate
β_ij = a_i + (r_i − r_j)·n_i/d_i per wall pair without a branch (with ``wall_viscosity`` 1 in
the viscous term); imposed, they get no rows and take β = 1. Extrapolated: a = 0 and d_i held
at ≥ l0/2 (a particle pressed onto the surface would otherwise give the wall an unbounded
velocity); a particle with no wall surface in reach (a wall given only as particles) gets
a = 2, the mirror −u_i, in both.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..particles import FLUID
from .wall_law import nearest_surface

FALLBACK = 2.0  # the mirror u_j = −u_i, where no surface is known


@njit(parallel=True, cache=True)
def extrapolation_frames(x, kind, dim, l0, reach, tanks, tank_open, boxes, segs, frame):
    """frame[i] = (0, n_i/max(d_i, l0/2)) for the fluid particles within ``reach`` of a wall
    surface, (FALLBACK, 0) for the rest (module docstring)."""
    for i in prange(x.shape[0]):
        frame[i, 0] = FALLBACK
        frame[i, 1] = frame[i, 2] = frame[i, 3] = 0.0
        if kind[i] != FLUID:
            continue
        d, nx, ny, nz = nearest_surface(x, i, dim, tanks, tank_open, boxes, segs)
        if d < reach:
            s = 1.0 / max(d, 0.5 * l0)
            frame[i, 0] = 0.0
            frame[i, 1] = nx * s
            frame[i, 2] = ny * s
            frame[i, 3] = nz * s


# the frames of the imposed velocity: none, and the sweeps take β = 1 without evaluating it
NO_FRAMES = np.zeros((0, 4))


class WallVelocity:
    """The frames of the case's wall condition (``physics.wall_velocity``): none when
    imposed, recomputed for the present positions and rows at each call when extrapolated
    (the sweeps at x^k, the predictor and the material update, both call it)."""

    def __init__(self, extrapolated: bool, l0: float, re: float, guard):
        self.extrapolated = extrapolated
        self.l0, self.reach, self.guard = l0, re, guard
        self.frame = NO_FRAMES

    def frames(self, m) -> np.ndarray:
        if not self.extrapolated:
            return self.frame
        n = m.particles.n
        if self.frame.shape[0] != n:
            self.frame = np.zeros((n, 4))
        g = self.guard
        extrapolation_frames(m.particles.x, m.particles.kind, m.dim, self.l0, self.reach,
                             g.tanks, g.tank_open, g.boxes, g.segs, self.frame)
        return self.frame
