"""Phase bookkeeping (method.md §3) fused with the strain rate (§7) and the smoothed
pressure (§8.1): one kernel, one neighbour sweep per particle, written to particle i only.
"""

from __future__ import annotations

import math

from numba import njit, prange

from ..kernel import support, weight
from ..neighbors import pair_vector
from ..specialize import by_geometry
from ..operators import (ZERO6, ZERO9, add_moment, add_velocity_gradient,
                         pair_velocity_difference, renormalised, strain_magnitude, wall_factor,
                         wall_frame)

FLUID = 0
SEDIMENT = 1


@njit(inline="always", cache=True)
def blended_density(conc, rho_sat, rho_w):
    """ρ_i of a sediment particle: ρ_sat, blended with water for C ≤ 0.5 (§3)."""
    if conc > 0.5:
        return rho_sat
    return conc * rho_sat + (1.0 - conc) * rho_w


@njit(inline="always", cache=True)
def _material_rows(rows, x, u, p, kind, phase, start, nbr, re, n0, dim, box, periodic, wrap,
                   mirror, frame, terms, deviatoric, rho_sat, rho_w, e_mag, conc, p_smooth, rho):
    # ``terms``, a constant of each compiled copy: with EXTRAPOLATED the wall pairs' β_ij of
    # ``frame`` (boundaries/wall_velocity.py), whose rows the other copies do not read; with
    # CORRECTED the gradient renormalised by the moment matrix (operators.renormalised)
    extrapolated = terms & EXTRAPOLATED
    corrected = terms & CORRECTED
    re2 = re * re
    cg = dim / n0
    for k in prange(rows.shape[0]):
        i = rows[k]
        g = ZERO9
        mm = ZERO6
        fr = wall_frame(frame, i) if extrapolated else (1.0, 0.0, 0.0, 0.0)
        sw = 0.0
        ss = 0.0
        sp = 0.0
        for kk in range(start[i], start[i + 1]):
            j = nbr[kk]
            rx, ry, rz = pair_vector(x, i, j, dim, box, periodic, wrap)
            r2, inside = support(rx * rx + ry * ry + rz * rz, re2)
            w = weight(math.sqrt(r2), re)
            beta = wall_factor(fr, rx, ry, rz) if extrapolated else 1.0
            ux, uy, uz = pair_velocity_difference(u, i, j, kind, dim, mirror, beta)
            wg = cg * w / r2
            g = add_velocity_gradient(g, ux, uy, uz, wg, rx, ry, rz)
            if corrected:
                mm = add_moment(mm, wg, rx, ry, rz)
            wf = w if kind[j] == FLUID else 0.0
            sw += wf
            sp += wf * p[j]
            ss += wf if phase[j] == SEDIMENT else 0.0
        if corrected:
            g = renormalised(g, mm, dim)
        e_mag[i] = strain_magnitude(g, dim, deviatoric)
        if sw > 0.0:
            conc[i] = ss / sw
            p_smooth[i] = max(0.0, sp / sw)
        else:
            conc[i] = 1.0 if phase[i] == SEDIMENT else 0.0
            p_smooth[i] = max(0.0, p[i])
        if phase[i] == SEDIMENT:
            rho[i] = blended_density(conc[i], rho_sat, rho_w)


EXTRAPOLATED, CORRECTED = 1, 2  # the terms of a material_state copy, or-ed


def _material_state(D, WRAP, TERMS):
    @njit(parallel=True, fastmath=True, cache=True)
    def material_state(rows, x, u, p, kind, phase, start, nbr, re, n0, dim, box, periodic,
                       mirror, frame, deviatoric, rho_sat, rho_w, e_mag, conc, p_smooth, rho):
        """For the fluid particles ``rows``: |E| (§7), C_i = Σ_sed W / Σ_fluid W (§3; without
        fluid neighbours [C] the particle's own phase: 1 for a grain thrown clear of the
        bed, which keeps its ρ_sat and friction, where §3's 0 would give it the density of
        water), p̃_i = max(0, Σ p_j W / Σ W) over fluid neighbours (§8.1, p_i without
        them), and ρ_i of sediment particles (§3). Boundary rows keep their zeros.

        ``rows`` lists the particles to update (all fluid rows, or only the sediment when a
        Newtonian water without SPS needs none of this): looping over them, rather than over
        all rows skipping the others, shares the work evenly between threads, since a spatial
        sort puts the bed in one block of rows. Compiled with the dimension and periodicity
        constant, like the sweeps of ``stepping``. Wall neighbours enter the velocity gradient
        with their own velocity or the mirror; ``material_state.variant(EXTRAPOLATED)`` scales
        their differences by β_ij of ``frame`` (the extrapolated wall), the others do not read
        it; ``variant(CORRECTED)`` (or-ed with EXTRAPOLATED) renormalises the velocity gradient
        by the moment matrix (``physics.velocity_gradient = "corrected"``)."""
        _material_rows(rows, x, u, p, kind, phase, start, nbr, re, n0, D, box, periodic, WRAP,
                       mirror, frame, TERMS, deviatoric, rho_sat, rho_w, e_mag, conc,
                       p_smooth, rho)
    return material_state


material_state = by_geometry(_material_state, (0, EXTRAPOLATED, CORRECTED,
                                                EXTRAPOLATED | CORRECTED))
