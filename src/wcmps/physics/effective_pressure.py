"""Effective (inter-granular) pressure p_s for the rheology (method.md §8).

A component with one method, ``compute(particles, fluid, sediment)``, that fills
``particles.p_s`` for the sediment particles (from the smoothed pressure p̃ already stored
there) and returns, per particle, whether its column holds water (immersed grains, §9.2) or
not (dry grains). The column method of §8.2–8.3 is the first implementation; a better
estimate (an iterated effective-stress field, say) replaces it by registering another class
under its option name.

Bed surface [C]: the top of the highest sediment particle with C > 0.5 of a column lies half
a spacing above its centre (a particle stands for a cell l0 wide, as in the geometry fills);
p_bed is the p̃ of the column's top layer (``_bed_pressure``) extrapolated hydrostatically
to there with ρ_sat, so that p_s at depth d below the surface is (ρ_sat − ρ_w) g d rather
than that of d − l0/2. The water surface is likewise
half a spacing above the highest water particle.

``column_overburden`` [C] does without pressures: p_s = (ρ_sat − ρ_w) g d in a column with
water, ρ_sat g d in a dry one, d the depth below the column's bed surface. The WC-MPS
pressure vanishes wherever n < β n0, which is every particle of a granular layer thinner
than about r_e; this estimate keeps the friction of such layers (docs/validation.md, V5).
``column_mass`` [C] is the same with d the depth of sediment above i counted by its mass
(``_mass_depth``): the free-surface rule lets the top row sink by about l0/4 into the one
below it (measured on the layer of ``granular_incline.toml``), and the height to the top
then misses that much of the overburden everywhere below; in a layer near its friction
limit the μ(I) shear rate moves about ten times the relative error of p_s
(docs/validation.md, "Steady granular flow down an incline").
"""

from __future__ import annotations

import math

import numpy as np
from numba import get_num_threads, njit, prange

SEDIMENT = 1
MODES = {"column_buoyant": 0, "total_minus_hydrostatic": 1, "total": 2, "column_overburden": 3,
         "column_mass": 4}


@njit(parallel=True, cache=True)
def column_index(x, lo, width, shape, dim, out):
    """The column of every particle (§8.2): cells ``width`` wide along the horizontal axes,
    numbered in C order, the outermost stretched to the domain's edge."""
    for i in prange(x.shape[0]):
        c = 0
        for d in range(dim - 1):
            k = int(math.floor((x[i, d] - lo[d]) / width))
            c = c * shape[d] + min(max(k, 0), shape[d] - 1)
        out[i] = c


@njit(parallel=True, cache=True)
def _column_tops(rows, x, phase, conc, col, ncol, vert, nt):
    """Per column the elevation of the highest sediment particle with C > 0.5 and of the
    highest water particle among the fluid ``rows``. Each of ``nt`` blocks of rows (one per
    thread) keeps its own maxima, merged at the end (a maximum does not depend on the
    order)."""
    bz = np.full((nt, ncol), -np.inf)
    wz = np.full((nt, ncol), -np.inf)
    n = rows.shape[0]
    for t in prange(nt):
        for k in range(t * n // nt, (t + 1) * n // nt):
            i = rows[k]
            c = col[i]
            z = x[i, vert]
            if phase[i] == SEDIMENT:
                if conc[i] > 0.5 and z > bz[t, c]:
                    bz[t, c] = z
            elif z > wz[t, c]:
                wz[t, c] = z
    bed_z = np.empty(ncol)
    water_z = np.empty(ncol)
    for c in prange(ncol):
        b = w = -np.inf
        for t in range(nt):
            b = max(b, bz[t, c])
            w = max(w, wz[t, c])
        bed_z[c] = b
        water_z[c] = w
    return bed_z, water_z


@njit(cache=True)
def _bed_pressure(sediment, x, conc, p_smooth, col, ncol, vert, bed_z, l0, rho_sat, g):
    """p at each column's bed surface z_b [C]: the weighted mean of p̃_k + ρ_sat g (z_k − z_b)
    over the column's sediment with C > 0.5, weights max(0, 1 − (z_b − z_k)/l0): the top
    layer. Taking the single highest particle's p̃ makes p_bed jump whenever two particles
    of nearly equal height swap rank, which shifts p_s of the whole column (by ~50 Pa at a
    side wall, where the p̃ of neighbouring particles differ); the weighted mean is
    continuous in the positions. Sequential, so that the sums keep the rows' order."""
    sw = np.zeros(ncol)
    sp = np.zeros(ncol)
    for k in range(sediment.shape[0]):
        i = sediment[k]
        if conc[i] <= 0.5:
            continue
        c = col[i]
        d = bed_z[c] - x[i, vert]
        w = 1.0 - d / l0
        if w > 0.0:
            sw[c] += w
            sp[c] += w * (p_smooth[i] - rho_sat * g * d)
    bed_p = np.zeros(ncol)
    for c in range(ncol):
        if sw[c] > 0.0:
            bed_p[c] = sp[c] / sw[c]
    return bed_p


@njit(parallel=True, cache=True)
def _mass_depth(rows, x, conc, first, vert, l0, span, depth):
    """Per sediment particle i of ``rows`` (sorted by column, the column k's rows from
    ``first[k]``), the depth of the sediment with C > 0.5 above it in its column, from its
    mass: Σ_j S((z_j − z_i)/l0) l0^D / A, S the ramp from 0 at −½ to 1 at +½ (j level with i
    counts half, i itself half: a lattice gives (k + ½) l0 below k rows), A the column's
    cross-section that the sediment fills, its extent along each horizontal axis plus l0,
    at most ``span`` (a column cut by a wall or the bed's end holds fewer particles per
    row). Sorted by height, a column costs O(N log N)."""
    dim = x.shape[1]
    for k in prange(first.shape[0] - 1):
        a, b = first[k], first[k + 1]
        m = 0
        z = np.empty(b - a)
        area = 1.0
        for d in range(dim - 1):
            lo, hi = np.inf, -np.inf
            for q in range(a, b):
                i = rows[q]
                if conc[i] > 0.5:
                    lo = min(lo, x[i, d])
                    hi = max(hi, x[i, d])
            area *= min(hi - lo + l0, span[k, d]) if hi >= lo else span[k, d]
        for q in range(a, b):
            i = rows[q]
            if conc[i] > 0.5:
                z[m] = x[i, vert]
                m += 1
        z = np.sort(z[:m])
        cell = l0 ** dim / area
        for q in range(a, b):
            i = rows[q]
            zi = x[i, vert]
            # the rows wholly above, then the ramp over those within half a spacing
            j0 = np.searchsorted(z, zi - 0.5 * l0)
            j1 = np.searchsorted(z, zi + 0.5 * l0)
            s = float(m - j1)
            for j in range(j0, j1):
                s += (z[j] - zi) / l0 + 0.5
            depth[i] = s * cell


@njit(parallel=True, cache=True)
def column_pressure(rows, x, conc, col, vert, bed_z, bed_p, water_z, mode, rho_sat,
                    rho_w, g, half, floor, p_s, wet):
    """p_s from p̃ (held in ``p_s`` on entry) per §8.3–8.4, in place, for the sediment
    particles ``rows`` (a list rather than a test of every row: a spatial sort puts the bed
    in one block of rows, which a split of all rows would give to one thread)."""
    buoyant = (rho_sat - rho_w) / rho_sat
    for k in prange(rows.shape[0]):
        i = rows[k]
        c = col[i]
        w = water_z[c] > -np.inf
        wet[i] = w
        ps = p_s[i]
        if mode >= 3:
            # Geostatic: the (buoyant) weight of the sediment above i in its column, no
            # pressures involved; ``column_mass`` has its depth by mass in ``p_s`` on entry.
            depth = ps if mode == 4 else bed_z[c] + half - x[i, vert]
            ps = (rho_sat - rho_w if w else rho_sat) * g * depth
        elif w and mode == 0:
            ps = (ps - (bed_p[c] - rho_sat * g * half)) * buoyant
        elif w and mode == 1:
            ps = ps - rho_w * g * max(0.0, water_z[c] + half - x[i, vert])
        if conc[i] < 0.5 or ps < floor:
            ps = floor
        p_s[i] = ps


class ColumnEffectivePressure:
    """§8.2–8.4 with the option ``effective_pressure`` selecting the formula of §8.3."""

    def __init__(self, mode: str, domain_min, domain_max, dim: int, l0: float, width_over_l0: float,
                 g: float, rho_w: float, rho_sat: float, floor: float):
        self.mode = MODES[mode]
        self.dim = dim
        self.width = width_over_l0 * l0
        self.lo = np.asarray(domain_min[: dim - 1], float)
        span = np.asarray(domain_max[: dim - 1], float) - self.lo
        self.shape = np.maximum(1, np.ceil(span / self.width).astype(np.int64))
        self.ncol = int(np.prod(self.shape))
        # each column's extent along the horizontal axes, the last one cut at the domain's
        # edge, in the columns' C order
        edges = [np.minimum(self.lo[d] + self.width * np.arange(self.shape[d] + 1),
                            domain_max[d]) for d in range(dim - 1)]
        self.span = np.stack([a.ravel() for a in np.meshgrid(
            *[np.diff(e) for e in edges], indexing="ij")], axis=1) if dim > 1 else np.ones((1, 0))
        self.g, self.rho_w, self.rho_sat, self.floor = g, rho_w, rho_sat, floor
        self._no_bed_p = np.zeros(self.ncol)
        self.l0 = l0

    def columns(self, x: np.ndarray) -> np.ndarray:
        col = np.empty(x.shape[0], np.int64)
        column_index(x, self.lo, self.width, self.shape, self.dim, col)
        return col

    def compute(self, P, fluid: np.ndarray, sediment: np.ndarray,
                g: float | None = None) -> np.ndarray:
        """Fill P.p_s (holding p̃ on entry) for the sediment particles ``sediment``, with the
        bed and water surfaces from the ``fluid`` rows (§8.2); return the wet flag per
        particle. ``g`` is the gravity acting now (less than the case's while
        ``physics.gravity_ramp`` loads the fill): the weights in p_s are those it gives."""
        g = self.g if g is None else g
        vert = self.dim - 1
        col = self.columns(P.x)
        bed_z, water_z = _column_tops(fluid, P.x, P.phase, P.conc, col, self.ncol, vert,
                                       get_num_threads())
        # the bed surface's p̃, which only column_buoyant subtracts
        bed_p = (_bed_pressure(sediment, P.x, P.conc, P.p_s, col, self.ncol, vert, bed_z,
                               self.l0, self.rho_sat, g) if self.mode == 0 else self._no_bed_p)
        if self.mode == 4:
            order = sediment[np.argsort(col[sediment], kind="stable")]
            first = np.searchsorted(col[order], np.arange(self.ncol + 1))
            _mass_depth(order, P.x, P.conc, first, vert, self.l0, self.span, P.p_s)
        wet = np.zeros(P.n, np.bool_)
        column_pressure(sediment, P.x, P.conc, col, vert, bed_z, bed_p, water_z,
                        self.mode, self.rho_sat, self.rho_w, g, 0.5 * self.l0, self.floor,
                        P.p_s, wet)
        return wet


EFFECTIVE_PRESSURE = {name: ColumnEffectivePressure for name in MODES}


def make_effective_pressure(case, l0: float):
    """The component named by ``physics.effective_pressure`` for this case."""
    ph, mat = case.physics, case.materials
    rho_w = mat.water.density
    cls = EFFECTIVE_PRESSURE[ph.effective_pressure]
    return cls(ph.effective_pressure, case.domain.min, case.domain.max, case.dim, l0,
               ph.column_width, abs(ph.gravity[-1]) or math.hypot(*ph.gravity), rho_w,
               mat.sediment.saturated_density(rho_w), ph.p_s_floor)
