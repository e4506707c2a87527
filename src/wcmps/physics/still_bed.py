"""A still sand bed [C]: sediment at rest far below the bed's surface is held there.

Most of a deep bed does not take part in the flow above it, yet the step integrates every
grain of it. With ``physics.still_bed_depth = h`` (m; 0, the default, is off), a sediment
particle is *still* when its centre lies more than h below the centre of its column's top
grain (§8.2's column top, ``effective_pressure._column_tops``), it has no water or
open-boundary neighbour, and it and its sediment neighbours move on average slower than
``physics.still_bed_speed`` (their velocity's exponential mean over
``physics.still_bed_time``, ``Particles.u_mean``: the particles' jitter, mm/s in a bed at
c0 = 30 m/s, averages out, a creep does not). A still particle has velocity 0, keeps its
position, and the predictor, the corrector, the collisions, the strain rate and the
rheology skip it (``Model.moving_rows``). It keeps a number density and an EOS pressure,
so the grains above rest on it as they would on the bed, and the neighbours' viscous terms
see a particle at rest with the viscosity of sand at rest (η_max, §9.6). It wakes, from
rest, when the bed surface above it comes within h (a scour hole deepening), water reaches
its neighbourhood, or a neighbour's mean speed exceeds the limit (a creep or a slide
reaching it).

The marks are set at every neighbour-list build from t = still_bed_time on (the means start
at 0), from the particles' state then, and are part of that state (``Particles.still``,
``u_mean``: checkpoints keep them, a restart does not set them again), so a restarted run
goes on exactly. The price of h is measured, not assumed: the
S2 scour depth with and without it in docs/validation.md.
"""

from __future__ import annotations

from numba import get_num_threads, njit, prange

from ..particles import DUMMY, FLUID, SEDIMENT, WALL
from .effective_pressure import _column_tops


@njit(inline="always", cache=True)
def _speed2(v, i, dim):
    s = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1]
    return s + v[i, 2] * v[i, 2] if dim == 3 else s


@njit(parallel=True, cache=True)
def mark_still(rows, x, u, u_mean, kind, phase, start, nbr, col, bed_z, vert, depth, speed,
               eta_rest, still, e_mag, eta):
    """Still marks of the sediment ``rows`` (module docstring): deeper than ``depth`` below
    ``bed_z`` of their column, only sediment, wall and dummy neighbours, and a mean speed
    below ``speed`` of its own and of its sediment neighbours. A row that becomes still or
    wakes starts from rest (u = ū = 0); a still one has |E| = 0, η = ``eta_rest``. Writes
    row i only."""
    dim = x.shape[1]
    s2 = speed * speed
    for k in prange(rows.shape[0]):
        i = rows[k]
        s = bed_z[col[i]] - x[i, vert] > depth and _speed2(u_mean, i, dim) < s2
        if s:
            for kk in range(start[i], start[i + 1]):
                j = nbr[kk]
                kj = kind[j]
                if kj == FLUID and phase[j] == SEDIMENT:
                    if _speed2(u_mean, j, dim) >= s2:
                        s = False
                        break
                elif kj != WALL and kj != DUMMY:
                    s = False
                    break
        if s != (still[i] == 1):
            for d in range(dim):
                u[i, d] = 0.0
                u_mean[i, d] = 0.0
        if s:
            e_mag[i] = 0.0
            eta[i] = eta_rest
        still[i] = 1 if s else 0


@njit(parallel=True, cache=True)
def follow(rows, u, a, u_mean):
    """ū += a (u − ū) on ``rows``: the exponential mean of the velocity, a = Δt/τ."""
    for k in prange(rows.shape[0]):
        i = rows[k]
        for d in range(u.shape[1]):
            u_mean[i, d] += a * (u[i, d] - u_mean[i, d])


class StillBed:
    """Sets ``Particles.still`` at each neighbour-list build (``mark``) from the mean
    velocities that ``follow`` keeps after every step."""

    def __init__(self, depth: float, speed: float, time: float, effective_pressure,
                 eta_rest: float):
        self.depth = depth
        self.speed = speed
        self.time = time
        self.columns = effective_pressure
        self.eta_rest = eta_rest

    def follow(self, P, rows, dt: float) -> None:
        follow(rows, P.u, min(1.0, dt / self.time), P.u_mean)

    def mark(self, P, fluid_rows, sediment_rows, nlist) -> None:
        vert = P.dim - 1
        ep = self.columns
        col = ep.columns(P.x)
        # the tops from today's particles, not those update_materials found a step ago: a
        # restart rebuilds without them, and the marks must come out the same
        bed_z, _ = _column_tops(fluid_rows, P.x, P.phase, P.conc, col, ep.ncol, vert,
                                get_num_threads())
        mark_still(sediment_rows, P.x, P.u, P.u_mean, P.kind, P.phase, nlist.start, nlist.nbr,
                   col, bed_z, vert, self.depth, self.speed, self.eta_rest, P.still, P.e_mag,
                   P.eta)
