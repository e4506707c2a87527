"""Geometry fills: lattice particles for fluid regions and wall/dummy layers (method.md §13.1).

Fluid regions are filled with particle centres at l0/2 from their faces, so each particle
stands for a volume l0^D and the wall surface lies half a spacing outside the outermost
fluid particles. Boundary particles are lattice points inside a solid within
``boundary_layers · l0`` of its surface; the first layer is ``wall``, deeper ones ``dummy``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from ..boundaries.motion import Kinematics
from ..errors import CaseError
from ..particles import DUMMY, FLUID, SEDIMENT, WALL, WATER
from ..stepping import time_step
from .schema import MAX_STEPS, MEMORY_SHARE, Case, FluidBox, Polyline, Tank, WallBox

# The size check (numerics.allow_large), from the case alone, before anything is allocated.
# A particle holds its arrays, scratch and collision sub-list (measured: 240 B in 2D, 320 B
# in 3D) and 4 B per slot of the padded neighbour list (1.125 x its most neighbours + 4 slots,
# neighbors._slots); a rebuild's copies raise the peak by about half (peak RSS 1.46 x
# Model.bytes_per_particle at 850,000 particles in 2D).
_PARTICLE_BYTES = 320.0
_PEAK = 1.5
# While a box is filled each lattice point of its bounding box holds its coordinates in the
# meshgrid and stacked, the per-face depths and a few masks (_lattice, solid_depth).
_POINT_BYTES_PER_DIM, _POINT_BYTES = 24.0, 32.0
# A neighbour-search cell: its start in the sort and the sort's copy (int64), for the list's
# grid and the eos_copy dummies' own.
_CELL_BYTES = 32.0
# Past these no flag helps: neighbour indices are uint32, and beyond 2^50 steps t + Δt
# loses Δt to rounding.
_MOST_PARTICLES = 2.0**32
_MOST_STEPS = 2.0**50


@dataclass
class Size:
    """What a case needs (``estimate``): particles, peak bytes, steps of the first Δt."""

    particles: float
    bytes: float
    biggest: str  # the key of the largest share of the memory
    steps: float
    dt: float
    dt_limit: str


def _cells(lo, hi, l0) -> float:
    """Lattice points in a box, as a float (inf rather than an overflow)."""
    return math.prod(max(0.0, (b - a) / l0) for a, b in zip(lo, hi))


def _shares(case: Case):
    """(key, particles, lattice points filled) of each fill and wall; in Python floats,
    which overflow to inf without a warning."""
    l0 = case.particles.l0
    t = case.particles.boundary_layers * l0

    def bounds(pts, pad=0.0):
        return [min(c) - pad for c in zip(*pts)], [max(c) + pad for c in zip(*pts)]

    for k, f in enumerate(case.fluid):
        if isinstance(f, FluidBox):
            n = _cells(f.min, f.max, l0)
            yield f"fluid[{k}]", n, n
        else:
            v = f.vertices
            area = 0.5 * abs(sum(v[j - 1][0] * v[j][1] - v[j][0] * v[j - 1][1]
                                 for j in range(len(v))))
            yield f"fluid[{k}]", area / l0 / l0, _cells(*bounds(v), l0)
    for k, w in enumerate(case.walls):
        if isinstance(w, Polyline):
            p = w.points
            length = sum(math.dist(p[j - 1], p[j]) for j in range(1, len(p)))
            yield f"walls[{k}]", (length + 2 * t) / l0 * (t / l0), _cells(*bounds(p, t), l0)
        elif isinstance(w, Tank):
            hi = [b + t for b in w.max]
            if w.open_top:
                hi[-1] = w.max[-1]
            box = _cells([a - t for a in w.min], hi, l0)
            yield f"walls[{k}]", _shell(box, _cells(w.min, w.max, l0)), box
        else:
            box = _cells(w.min, w.max, l0)
            inner = _cells([a + t for a in w.min], [b - t for b in w.max], l0)
            yield f"walls[{k}]", _shell(box, inner), box


def _shell(box: float, inner: float) -> float:
    return box - inner if box < math.inf else box  # inf - inf would be NaN


def estimate(case: Case) -> Size:
    """Particles, peak memory and steps of a case, from its volumes and its first Δt."""
    pc, dim, ph, tm = case.particles, case.dim, case.physics, case.time
    l0 = pc.l0
    reach = pc.re_over_l0 + case.numerics.neighbor_skin  # (r_e + skin) / l0
    ball = math.pi * reach * reach if dim == 2 else 4.0 / 3.0 * math.pi * reach * reach * reach
    per_particle = _PEAK * (_PARTICLE_BYTES + 4.0 * (1.125 * ball + 4.0))
    per_point = _POINT_BYTES_PER_DIM * dim + _POINT_BYTES
    parts = list(_shares(case)) or [("fluid", 0.0, 0.0)]
    particles = sum(n for _, n, _ in parts)
    held = {key: n * per_particle for key, n, _ in parts}
    filling = {key: points * per_point for key, _, points in parts}  # one box at a time
    cell = 0.5 * reach * l0
    grid = _CELL_BYTES * math.prod(
        (b - a) / cell + 1.0 for a, b in zip(case.domain.min, case.domain.max))
    top = max(sum(held.values()), max(filling.values()))
    biggest = ("domain" if grid >= top else max(held, key=held.get)
               if sum(held.values()) >= max(filling.values()) else max(filling, key=filling.get))
    # The first Δt (§15) as the model takes it: fluid at its initial speed, the largest
    # viscosity of the phases present at rest plus the artificial share, the lightest phase.
    # At rest the Bingham term tends to τ_y m / 2 (§9.4); Herschel–Bulkley and μ(I) are
    # taken at their cap.
    water = case.materials.water
    sed = case.materials.sediment
    phases = {f.phase for f in case.fluid} or {"water"}
    eta = water.viscosity
    if water.rheology == "bingham":
        eta = min(water.eta_max, eta + 0.5 * water.yield_stress * water.regularization_m)
    elif water.rheology == "herschel_bulkley":
        eta = water.eta_max
    rho = [water.density] if "water" in phases else []
    if "sediment" in phases:
        eta = max(eta, sed.eta_max)
        rho.append(sed.saturated_density(water.density))
    eta += water.density * ph.artificial_viscosity * ph.c0 * l0
    u0 = max([math.hypot(*f.velocity) for f in case.fluid if f.velocity] + [0.0])
    dt, limit = time_step(l0, ph.c0, u0, min(rho), eta, dim, tm.cfl, tm.visc_number, tm.dt_max)
    cap = tm.max_steps or math.inf
    steps = sum(min(t / dt if dt > 0 else math.inf if t > 0 else 0.0, cap)
                for t in (tm.relaxation, tm.end))
    return Size(particles=particles, bytes=top + grid, biggest=biggest, steps=steps, dt=dt,
                dt_limit=limit)


def total_memory() -> float:
    """Physical memory of the machine (bytes); inf where the system does not say."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return math.inf


def _gib(b: float) -> str:
    return f"{b / 2**30:.3g} GiB"


def check_size(case: Case, file: str = "<case>") -> Size:
    """Refuses a case too large for this machine or too long to run, unless
    numerics.allow_large, and one past what the code can index at all."""
    s = estimate(case)
    l0 = case.particles.l0
    anyway = "numerics.allow_large = true or --allow-large goes ahead anyway"
    steps_key = "time.relaxation" if case.time.relaxation > case.time.end else "time.end"
    steps_text = (f"about {s.steps:.3g} steps of the first Δt = {s.dt:.3g} s ({s.dt_limit} "
                  f"limit) for relaxation + end = {case.time.relaxation + case.time.end:g} s")
    if not case.numerics.allow_large:
        ram = total_memory()
        if s.bytes > MEMORY_SHARE * ram:
            raise CaseError(file, s.biggest, f"expected a case that fits in memory: about "
                            f"{s.particles:.3g} particles at l0 = {l0:g} m need about "
                            f"{_gib(s.bytes)}, more than {MEMORY_SHARE:.0%} of this machine's "
                            f"{_gib(ram)}; {anyway}")
        if s.steps > MAX_STEPS:
            raise CaseError(file, steps_key, f"expected at most {MAX_STEPS:.0e} steps: "
                            f"{steps_text}; time.max_steps caps them, {anyway}")
    if s.particles >= _MOST_PARTICLES:
        raise CaseError(file, s.biggest, f"expected fewer than 2^32 particles (neighbour "
                        f"indices are 32-bit), got about {s.particles:.3g} at l0 = {l0:g} m")
    if s.steps > _MOST_STEPS:
        raise CaseError(file, steps_key, f"expected at most 2^50 steps (t + Δt stalls in "
                        f"float64 beyond), got {steps_text}")
    return s


def _lattice(anchor, lo, hi, l0):
    """Points anchor + (k + 1/2) l0 lying in [lo, hi] per axis."""
    axes = []
    for a, lo_d, hi_d in zip(anchor, lo, hi):
        k0 = int(np.floor((lo_d - a) / l0 - 0.5 + 1e-9))
        k1 = int(np.ceil((hi_d - a) / l0 - 0.5 - 1e-9))
        c = a + (np.arange(k0, k1 + 1) + 0.5) * l0
        axes.append(c[(c >= lo_d - 1e-9 * l0) & (c <= hi_d + 1e-9 * l0)])
    grids = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=1)


def _inside_polygon(pts, verts):
    """Even-odd rule, vectorised over points."""
    x, y = pts[:, 0], pts[:, 1]
    inside = np.zeros(len(pts), dtype=bool)
    vx, vy = verts[:, 0], verts[:, 1]
    for k in range(len(verts)):
        x1, y1, x2, y2 = vx[k - 1], vy[k - 1], vx[k], vy[k]
        cross = (y1 > y) != (y2 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside ^= cross & (x < xc)
    return inside


def segments_of(poly: Polyline) -> np.ndarray:
    """(m, 5) rows x1, y1, x2, y2, s where s = +1 solid on the right, -1 on the left."""
    p = np.asarray(poly.points, float)
    s = 1.0 if poly.side == "right" else -1.0
    return np.column_stack([p[:-1], p[1:], np.full(len(p) - 1, s)])


def polyline_depth(pts, seg):
    """Distance into the solid side of a polyline (negative on the fluid side)."""
    best = np.full(len(pts), np.inf)
    depth = np.full(len(pts), -np.inf)
    for x1, y1, x2, y2, s in seg:
        d = np.array([x2 - x1, y2 - y1])
        t = np.clip(((pts - [x1, y1]) @ d) / (d @ d), 0.0, 1.0)
        foot = np.array([x1, y1]) + t[:, None] * d
        dist = np.linalg.norm(pts - foot, axis=1)
        # Right of the direction d has negative cross product.
        cross = d[0] * (pts[:, 1] - y1) - d[1] * (pts[:, 0] - x1)
        signed = np.where(-s * cross >= 0, dist, -dist)
        closer = dist < best - 1e-12
        best = np.where(closer, dist, best)
        depth = np.where(closer, signed, depth)
    return depth


def solid_depth(wall, pts, thickness):
    """Depth of points inside a wall's solid (<= 0 outside it)."""
    if isinstance(wall, Tank):
        lo, hi = np.asarray(wall.min), np.asarray(wall.max)
        below = lo - pts
        above = pts - hi
        if wall.open_top:
            above[:, -1] = -np.inf
        d = np.maximum(below, above).max(axis=1)
        inner_top = pts[:, -1] <= hi[-1] + 1e-12 if wall.open_top else np.ones(len(pts), bool)
        return np.where(inner_top, d, -np.inf)
    if isinstance(wall, WallBox):
        lo, hi = np.asarray(wall.min), np.asarray(wall.max)
        return np.minimum(pts - lo, hi - pts).min(axis=1)
    return polyline_depth(pts, segments_of(wall))


@dataclass
class Built:
    """Particle positions and kinds made from a case, plus wall data for the guard."""

    x: np.ndarray
    kind: np.ndarray
    u: np.ndarray
    phase: np.ndarray
    wall: np.ndarray  # index into case.walls, −1 for fluid


def _wall_candidates(wall, l0, thickness):
    if isinstance(wall, Polyline):
        p = np.asarray(wall.points, float)
        anchor = p[0]
        lo, hi = p.min(0) - thickness, p.max(0) + thickness
    else:
        anchor = np.asarray(wall.min, float)
        lo, hi = np.asarray(wall.min, float), np.asarray(wall.max, float)
        if isinstance(wall, Tank):
            lo = lo - thickness
            hi = hi + thickness
            if wall.open_top:
                hi[-1] = wall.max[-1]
    return _lattice(anchor, lo, hi, l0)


def build_particles(case: Case, file: str = "<case>") -> Built:
    """Fill fluid regions and wall layers; check that everything lies inside the domain."""
    check_size(case, file)
    l0 = case.particles.l0
    layers = case.particles.boundary_layers
    thickness = layers * l0
    dim = case.dim
    dlo, dhi = np.asarray(case.domain.min, float), np.asarray(case.domain.max, float)

    def check_inside(pts, key):
        out = np.any((pts < dlo - 1e-9 * l0) | (pts > dhi + 1e-9 * l0), axis=1)
        if out.any():
            raise CaseError(
                file, key,
                f"expected particles inside the domain {dlo.tolist()}..{dhi.tolist()}; "
                f"{int(out.sum())} lie outside (e.g. at {pts[out][0].round(6).tolist()})",
            )

    walls_x, walls_k, walls_i = [], [], []
    for k, w in enumerate(case.walls):
        pts = _wall_candidates(w, l0, thickness)
        d = solid_depth(w, pts, thickness)
        keep = (d > 0) & (d < thickness + 1e-9 * l0)
        pts, d = pts[keep], d[keep]
        if len(pts) == 0:
            raise CaseError(file, f"walls[{k}]", f"expected a solid at least l0 = {l0:g} thick; "
                            "it holds no lattice point")
        check_inside(pts, f"walls[{k}]")
        if w.motion is not None:
            _check_travel(case, k, pts, dlo, dhi, file)
            for j, other in enumerate(case.walls):
                if j == k:
                    continue
                inside = solid_depth(other, pts, thickness) > 1e-9 * l0
                if inside.any():
                    raise CaseError(file, f"walls[{k}].motion", f"expected a moving wall clear "
                                    f"of the others; it lies inside walls[{j}] (e.g. at "
                                    f"{pts[inside][0].round(6).tolist()})")
        walls_x.append(pts)
        walls_k.append(np.where(d < l0, WALL, DUMMY).astype(np.uint8))
        walls_i.append(np.full(len(pts), k, np.int64))
    fluid_x, fluid_u, fluid_ph = [], [], []
    for k, f in enumerate(case.fluid):
        if isinstance(f, FluidBox):
            # points on the upper faces are left out (an extent of a half-integer number of
            # spacings puts one there): they would lie l0/2 from the next fill's first row
            pts = _lattice(f.min, f.min, np.asarray(f.max, float) - 1e-6 * l0, l0)
        else:
            v = np.asarray(f.vertices, float)
            pts = _lattice(v[0], v.min(0), v.max(0), l0)
            pts = pts[_inside_polygon(pts, v)]
        if len(pts) == 0:
            raise CaseError(file, f"fluid[{k}]", f"expected a region at least l0 = {l0} wide")
        for j, w in enumerate(case.walls):
            pts = pts[solid_depth(w, pts, thickness) <= 0]
            if len(pts) == 0:
                raise CaseError(file, f"fluid[{k}]", f"expected fluid outside the walls; all of "
                                f"it lies inside walls[{j}] or the walls before it")
        check_inside(pts, f"fluid[{k}]")
        # A later fill cuts its region out of the earlier ones (e.g. a bed inside a pool).
        for j in range(len(fluid_x)):
            keep = ~_inside_fill(f, fluid_x[j])
            fluid_x[j], fluid_u[j], fluid_ph[j] = fluid_x[j][keep], fluid_u[j][keep], fluid_ph[j][keep]
        fluid_x.append(pts)
        vel = np.zeros(dim) if f.velocity is None else np.asarray(f.velocity, float)
        fluid_u.append(np.broadcast_to(vel, pts.shape))
        fluid_ph.append(np.full(len(pts), SEDIMENT if f.phase == "sediment" else WATER, np.uint8))
    if not fluid_x:
        raise CaseError(file, "fluid", "expected at least one fluid region")
    xb = np.concatenate(walls_x) if walls_x else np.zeros((0, dim))
    kb = np.concatenate(walls_k) if walls_k else np.zeros(0, np.uint8)
    wb = np.concatenate(walls_i) if walls_i else np.zeros(0, np.int64)
    # Overlapping walls share lattice points: keep one of each, the shallower kind.
    if len(xb):
        key = np.round(xb / (1e-3 * l0)).astype(np.int64)
        order = np.lexsort((kb,) + tuple(key.T))
        key, xb, kb, wb = key[order], xb[order], kb[order], wb[order]
        first = np.ones(len(xb), bool)
        first[1:] = np.any(key[1:] != key[:-1], axis=1)
        xb, kb, wb = xb[first], kb[first], wb[first]
    xf = np.concatenate(fluid_x)
    uf = np.concatenate(fluid_u)
    pc = case.particles
    if pc.jitter > 0.0:
        rng = np.random.default_rng(pc.jitter_seed)
        xf = xf + rng.uniform(-pc.jitter, pc.jitter, xf.shape) * l0
    if case.inflow or case.outflow:
        # open boundaries (method.md §14): their checks, and the inflow buffers after the
        # walls (ids: fill, walls, buffers)
        from ..boundaries.open_boundaries import lay_out

        phf = np.concatenate(fluid_ph)
        keep, xo, uo, pho, ko = lay_out(case, file, xf, uf, phf)
        xf, uf, phf = xf[keep], uf[keep], phf[keep]
        x = np.concatenate([xf, xb, xo])
        kind = np.concatenate([np.full(len(xf), FLUID, np.uint8), kb, ko])
        u = np.concatenate([uf, np.zeros_like(xb), uo])
        phase = np.concatenate([phf, np.full(len(xb), WATER, np.uint8), pho])
        wall = np.concatenate([np.full(len(xf), -1, np.int64), wb, np.full(len(xo), -1, np.int64)])
        return Built(x=x, kind=kind, u=u, phase=phase, wall=wall)
    x = np.concatenate([xf, xb])
    kind = np.concatenate([np.full(len(xf), FLUID, np.uint8), kb])
    u = np.concatenate([uf, np.zeros_like(xb)])
    phase = np.concatenate(fluid_ph + [np.full(len(xb), WATER, np.uint8)])
    wall = np.concatenate([np.full(len(xf), -1, np.int64), wb])
    return Built(x=x, kind=kind, u=u, phase=phase, wall=wall)


def _check_travel(case: Case, k: int, pts, dlo, dhi, file: str) -> None:
    """A moving wall stays inside the domain up to ``time.end`` (periodic axes wrap)."""
    end = case.time.end
    shift = Kinematics(case.walls[k].motion, case.dim).displacement(end)[: case.dim]
    moved = pts + np.where(case.domain.periodic, 0.0, shift)
    out = ~np.all((moved >= dlo) & (moved <= dhi), axis=1)  # an overflow to inf/NaN too
    if out.any():
        raise CaseError(file, f"walls[{k}].motion", f"expected the wall to stay inside the "
                        f"domain {dlo.tolist()}..{dhi.tolist()}; by t = {end:g} s it has moved "
                        f"by {shift.round(6).tolist()} m and {int(out.sum())} of its particles "
                        "lie outside (set motion.stop, or enlarge the domain)")


def _inside_fill(f, pts) -> np.ndarray:
    """Points within the region of a fill (its lattice extends l0/2 beyond no face)."""
    if isinstance(f, FluidBox):
        return np.all((pts >= np.asarray(f.min)) & (pts <= np.asarray(f.max)), axis=1)
    return _inside_polygon(pts, np.asarray(f.vertices, float))
