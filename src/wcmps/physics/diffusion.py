"""The enhanced scheme's number-density offset, its diffusive term and the hydrostatic start
(``physics.scheme = "enhanced"`` [C]; extends method.md §2, §5 and §6).

Each particle carries an offset o_i to its number density: n_i = Σ_j W_ij + o_i (§2 plus o),
and the EOS of §5 reads n_i. The offset changes only by a diffusive term, the δ-SPH term of
Molteni & Colagrossi (2009) with the hydrostatic correction of Fourtakas et al. (2019)
written on the pressure in MPS form:

    o_i ← o_i + Δt D_i,
    D_i = δ (r_e/2) c0 (1/K_i) (2D/(λ n0)) Σ_{j ∈ S_i} (p_j − p_i − ρ0_i g·r_ij) W_ij,

K_i = dp/dn at n_i (the Tait slope), r_ij = x_j − x_i, δ = 0.1 (``DELTA``; Molteni &
Colagrossi 2009, the DualSPHysics default), S_i the fluid neighbours of i's own phase that
are not at the free surface (Σ W ≥ β n0), and D_i = 0 for a particle at the free surface.
Since d(Σ W)/dt is the continuity equation in number-density form, n_i follows the
continuity equation with this term: a δ-SPH scheme in MPS variables. The term vanishes for
any hydrostatic field p = p0 + ρ0 g·x of a phase, on any neighbour set (walls, the surface
and the bed interface included), so it smooths the pressure noise without driving a flow
in water or a bed at rest; it acts between particles of one phase only, so it carries no
number density (no mass) across the water–sediment interface; its pair terms are
antisymmetric, so Σ K_i D_i = 0 within a phase. Walls take no part (DualSPHysics skips
boundary pairs too). Its diffusivity δ (r_e/2) c0 ≈ 0.2 c0 l0 (2D) needs no time-step limit
of its own at Δt = C_cfl l0/c0.

The hydrostatic start (§6, step 0 [C]): a fill at rest starts with p = its column's weight
(each vertical column of the fill at spacing l0, from its top particle at ρ |g| l0/2 down,
with each particle's density ρ0, ρ_w or ρ_sat), the offset set so that the EOS gives that p
at the initial positions, which stay on their lattice; the free-surface rule (p = 0 where
Σ W < β n0) is then not applied: a particle born at the surface keeps its offset and its
small pressure, one exposed later has Σ W + o < n0 and the EOS clips its p at p_min.
The walls then take the pressure extrapolated from the fill (§13.2); with the walls' own EOS
(``wall_pressure = "eos_copy"``) each wall-layer particle that the fill loads (p > 0) gets the
offset that gives its EOS that pressure, and the dummies copy it, so that the fill and the
walls start in the equilibrium of the conservative force's energy; a wall particle the fill
does not load keeps o = 0 and is loaded by water arriving later through Σ W alone.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..particles import FLUID

# δ of the diffusive term [F]: Molteni & Colagrossi 2009; the DualSPHysics default
DELTA = 0.1


@njit(parallel=True, cache=True)
def classes(kind, phase, nd, noff, surface, cls):
    """Each particle's class for the diffusive term: its phase + 1 where the term acts
    (fluid with Σ W = n − o at least ``surface`` = β n0), 0 elsewhere; the sweep
    (``stepping.predictor.variant(DIFFUSIVE)``) pairs a particle with the neighbours of its class."""
    for i in prange(kind.shape[0]):
        inner = kind[i] == FLUID and nd[i] - noff[i] >= surface
        cls[i] = phase[i] + 1 if inner else 0


def column_weight(x: np.ndarray, rho0: np.ndarray, l0: float, g: float) -> np.ndarray:
    """The weight of each particle's vertical column of a fill at rest (module docstring):
    columns are the particles within l0/2 of a lattice line (3D: of a vertical line of the
    lattice), from the top down; a gap of more than 1.5 l0 starts the column afresh."""
    up = x.shape[1] - 1
    key = np.round(x[:, :up] / l0).astype(np.int64)
    order = np.lexsort((-x[:, up],) + tuple(key.T[::-1]))
    p = np.zeros(len(x))
    prev, z_prev, p_prev, r_prev = None, 0.0, 0.0, 0.0
    for i in order:
        col = tuple(key[i])
        z = x[i, up]
        if col != prev or z_prev - z > 1.5 * l0:
            p[i] = rho0[i] * g * 0.5 * l0
        else:
            p[i] = p_prev + g * (z_prev - z) * 0.5 * (r_prev + rho0[i])
        prev, z_prev, p_prev, r_prev = col, z, p[i], rho0[i]
    return p

