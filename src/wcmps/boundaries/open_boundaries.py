"""Open boundaries (method.md §14): inflow and outflow sections, 2D, water entering.

Three categories of particle take part in a step, and the step's kernels already tell them
apart by one test (fluid or not), so open boundaries add no branch to them:

* fluid (``FLUID``): integrated by the predictor–corrector (§6);
* fixed boundary (``WALL``, ``DUMMY``): at rest or in rigid motion (§13, motion.py), with
  their constant mutual number density ``Model.n_const``;
* prescribed-motion buffer (``INFLOW``, ``OUTFLOW``): not integrated by the kernels (not
  fluid), and, like walls, listing only fluid neighbours. This module moves them
  (x* = x + Δt u after the predictor, x^{k+1} = x* after the corrector, so that the fluid
  sees them where they are at x*), and sets their pressure, and at an outflow their
  velocity, after the equation of state and before the corrector reads it (§14.1, §14.2).
  Their own number density is never used (n_const is 0 for them).

Particles change category, are added or removed only at a neighbour-list rebuild
(``exchange``, called by ``Model.rebuild`` before the sort; §6 step 7): a kind decides what a
particle's neighbour list holds, so a change of kind needs a rebuild anyway, and the list
is rebuilt whenever any particle (buffers included) has moved half the skin. Between two
rebuilds a buffer particle may be up to skin/2 past its section and stays a buffer until
then. At a rebuild:

* inflow (§14.1): a buffer particle at or past the section becomes fluid (``entered``);
  while the upstream-most buffer layer lies less than ``boundary_layers`` spacings behind
  the section, a new layer is added one spacing l0 behind it, on the same columns (the
  segment's lattice, so no overlap and no gap, and the free surface of a free-surface inlet
  stays half a spacing above the top row). The rule converts and inserts at the same
  displacement, so the buffer keeps ``boundary_layers`` layers: full kernel support for
  the first fluid layers. A fluid particle pushed back into the buffer (more than l0/2
  behind the section) leaves the domain there (``left`` at that inflow);
* outflow (§14.2): a fluid particle at or past the section becomes an outflow buffer
  particle (``left`` at that outflow); buffer particles ``boundary_layers`` spacings past
  the section are removed; with a prescribed ``level``, any particle past the section above
  the level is removed (a weir: if it was still fluid, it has ``left``).

Buffer pressure [C]: at a free-surface inlet hydrostatic below its surface,
p = ρ0 |g| (z_s − z); at a full inlet and at an outflow without a level extrapolated from
the fluid neighbours as at a wall (§13.2, a hydrostatically corrected Shepard average, i.e.
zero normal gradient of the piezometric pressure); at an outflow with a level hydrostatic
below the level (a pressure boundary that holds the tailwater depth). Outflow buffer
velocity: the Shepard average of the fluid neighbours' velocities (zero gradient), its
component along the outward normal clipped at 0, so that a flow that turns backwards at an
outflow meets a buffer that does not move back into the domain (it is then a layer at rest
along the normal, and no particle re-enters); without fluid neighbours it keeps its
velocity.

Accounting (§14.3): fluid particles per phase, ``initial + entered − left − removed =
present`` exactly, in integers (``Model.accounting``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..errors import CaseError
from ..kernel import weight
from ..neighbors import pair_vector
from ..particles import DUMMY, FLUID, INFLOW, OUTFLOW, WALL, WATER
from .walls import extrapolated_pressure

# Actions of ``_classify`` at a rebuild.
KEEP, ENTER, TO_BUFFER, LEAVE, DROP = 0, 1, 2, 3, 4
# Pressure / velocity modes of a buffer row (``_buffer_state``).
HYDROSTATIC_IN, EXTRAPOLATE_IN, EXTRAPOLATE_OUT, HYDROSTATIC_OUT = 0, 1, 2, 3
# Columns of the section table: origin, tangent, normal (inward at inflows, outward at
# outflows), length, type (0 inflow, 1 outflow), outflow level, inflow surface (NaN: none).
_AX, _AY, _TX, _TY, _NX, _NY, _LEN, _TYPE, _LEVEL, _SURF = range(10)


@njit(cache=True)
def _classify(x, kind, secs, l0, thick, action, where):
    """What each particle does at this rebuild (module docstring) and at which section;
    returns the number of particles with something to do. Serial: it runs at rebuilds only,
    over few sections, and writes only to row i."""
    todo = 0
    for i in range(x.shape[0]):
        action[i] = KEEP
        where[i] = -1
        ki = kind[i]
        if ki == WALL or ki == DUMMY:
            continue
        for k in range(secs.shape[0]):
            rx = x[i, 0] - secs[k, _AX]
            ry = x[i, 1] - secs[k, _AY]
            s = rx * secs[k, _TX] + ry * secs[k, _TY]
            if s < -0.5 * l0 or s > secs[k, _LEN] + 0.5 * l0:
                continue
            c = rx * secs[k, _NX] + ry * secs[k, _NY]
            if secs[k, _TYPE] == 0.0:
                if c < -thick - l0 or c > thick:
                    continue
                if ki == INFLOW and c >= 0.0:
                    action[i] = ENTER
                elif ki == FLUID and c < -0.5 * l0:
                    action[i] = LEAVE
            else:
                if c < 0.0 or c > thick + 2.0 * l0:
                    continue
                above = x[i, 1] > secs[k, _LEVEL]  # False for NaN: no level
                if ki == FLUID:
                    action[i] = LEAVE if above else TO_BUFFER
                elif ki == OUTFLOW and (c >= thick or above):
                    action[i] = DROP
            if action[i] != KEEP:
                where[i] = k
                todo += 1
            break
    return todo


@njit(parallel=True, cache=True)
def _buffer_state(xs, u, p, rho, kind, start, nbr, re, g, dim, box, periodic, rows, mode,
                  surf, nrm):
    """Pressure of the buffer rows and the outflow rows' velocity (module docstring), from
    their fluid neighbours at x*; writes only to the buffer rows, reads only fluid rows."""
    xp = np.zeros(3)
    for b in prange(rows.shape[0]):
        i = rows[b]
        m = mode[b]
        if m == HYDROSTATIC_IN or m == HYDROSTATIC_OUT:
            h = surf[b] - xs[i, dim - 1]
            p[i] = -rho[i] * g[dim - 1] * h if h > 0.0 else 0.0
        else:
            p[i] = extrapolated_pressure(i, xs, p, rho, kind, start, nbr, re, g, dim, box,
                                         periodic, False, xp)
        if m == EXTRAPOLATE_OUT or m == HYDROSTATIC_OUT:
            sw = 0.0
            ux = 0.0
            uy = 0.0
            for k in range(start[i], start[i + 1]):
                j = nbr[k]
                if kind[j] != FLUID:
                    continue
                rx, ry, rz = pair_vector(xs, i, j, dim, box, periodic)
                w = weight(math.sqrt(rx * rx + ry * ry + rz * rz), re)
                sw += w
                ux += w * u[j, 0]
                uy += w * u[j, 1]
            if sw > 0.0:
                ux /= sw
                uy /= sw
            else:
                ux = u[i, 0]
                uy = u[i, 1]
            un = ux * nrm[b, 0] + uy * nrm[b, 1]
            if un < 0.0:  # a reversed flow: the buffer does not come back in
                ux -= un * nrm[b, 0]
                uy -= un * nrm[b, 1]
            u[i, 0] = ux
            u[i, 1] = uy


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


class Section:
    """One section's geometry: origin a, unit tangent t (start → end), unit normal n."""

    def __init__(self, cfg, kind: str, index: int, l0: float, thick: float):
        self.cfg, self.kind, self.index, self.l0 = cfg, kind, index, l0
        self.a = np.asarray(cfg.start, float)
        self.b = np.asarray(cfg.end, float)
        self.length = float(np.linalg.norm(self.b - self.a))
        self.t = (self.b - self.a) / self.length
        self.n = _unit(cfg.normal)
        self.key = f"{kind}[{index}]"
        ncol = max(1, int(math.floor(self.length / l0 + 1e-9)))
        s = (np.arange(ncol) + 0.5) * l0 + 0.5 * (self.length - ncol * l0)
        self.surface = math.nan
        if kind == "inflow" and cfg.depth is not None:
            z = self.a[1] + s * self.t[1]
            self.surface = min(self.a[1], self.b[1]) + cfg.depth
            # the free surface half a spacing above the top row [C]
            s = s[z <= self.surface - 0.5 * l0 + 1e-9 * l0]
        self.columns = s
        self.level = math.nan if kind == "inflow" or cfg.level is None else cfg.level
        # the buffer's side of the section: behind an inflow, beyond an outflow
        self.depth_range = (-thick, 0.0) if kind == "inflow" else (0.0, thick + l0)

    def region(self) -> np.ndarray:
        """Corners of the section swept through its buffer."""
        lo, hi = self.depth_range
        return np.array([self.a + lo * self.n, self.b + lo * self.n, self.b + hi * self.n,
                         self.a + hi * self.n])

    def points(self, offsets: np.ndarray) -> np.ndarray:
        """The lattice points of the columns at normal offsets c."""
        c = np.repeat(offsets, len(self.columns))
        s = np.tile(self.columns, len(offsets))
        return self.a + s[:, None] * self.t + c[:, None] * self.n

    def discharge(self) -> float:
        """Expected discharge per unit width (m²/s): what the buffer's columns carry, each
        row of l0 at the speed U (= U × depth when the depth is a whole number of l0)."""
        if self.kind != "inflow":
            return math.nan
        return self.cfg.velocity * len(self.columns) * self.l0


def _overlap(p: np.ndarray, q: np.ndarray, tol: float) -> bool:
    """Whether two convex quadrilaterals overlap by more than ``tol`` (separating axes)."""
    for poly in (p, q):
        for k in range(4):
            e = poly[(k + 1) % 4] - poly[k]
            ax = np.array([-e[1], e[0]]) / np.linalg.norm(e)
            a, b = p @ ax, q @ ax
            if a.max() <= b.min() + tol or b.max() <= a.min() + tol:
                return False
    return True


def sections_of(case) -> list[Section]:
    l0 = case.particles.l0
    thick = case.particles.boundary_layers * l0
    return ([Section(s, "inflow", k, l0, thick) for k, s in enumerate(case.inflow)]
            + [Section(s, "outflow", k, l0, thick) for k, s in enumerate(case.outflow)])


def lay_out(case, file: str, x_fill: np.ndarray):
    """Checks where the sections lie (domain, walls, each other) and makes the initial
    inflow buffers; returns (mask of the fill points kept, buffer positions, velocities).
    Fill points inside an inflow buffer are dropped: the buffer takes their place."""
    from ..case.geometry import solid_depth

    secs = sections_of(case)
    l0 = case.particles.l0
    layers = case.particles.boundary_layers
    thick = layers * l0
    dlo, dhi = np.asarray(case.domain.min, float), np.asarray(case.domain.max, float)
    tol = 1e-9 * l0
    for sec in secs:
        if len(sec.columns) == 0:
            raise CaseError(file, sec.key, f"expected a section with room for a particle row "
                            f"(l0 = {l0:g} m)")
        for corner in sec.region():
            if np.any(corner < dlo - tol) or np.any(corner > dhi + tol):
                raise CaseError(file, sec.key, f"expected the section and its buffer "
                                f"({layers} layers {'behind' if sec.kind == 'inflow' else 'beyond'}"
                                f" it) inside the domain {dlo.tolist()}..{dhi.tolist()}; "
                                f"{corner.round(6).tolist()} lies outside")
        s = np.linspace(0.0, sec.length, max(3, int(math.ceil(4 * sec.length / l0)) + 1))[1:-1]
        probe = sec.a + s[:, None] * sec.t
        lo, hi = sec.depth_range
        probe = np.concatenate([probe, sec.points(np.arange(lo + 0.5 * l0, hi, l0))])
        for j, w in enumerate(case.walls):
            inside = solid_depth(w, probe, thick) > tol
            if inside.any():
                raise CaseError(file, sec.key, f"expected a section and buffer clear of the "
                                f"walls; it crosses walls[{j}] (e.g. at "
                                f"{probe[inside][0].round(6).tolist()})")
    for i, p in enumerate(secs):
        for q in secs[i + 1:]:
            if _overlap(p.region(), q.region(), tol):
                raise CaseError(file, q.key, f"expected sections apart; its buffer overlaps "
                                f"that of {p.key}")
    keep = np.ones(len(x_fill), bool)
    xs, us = [], []
    for sec in secs:
        if sec.kind != "inflow":
            continue
        r = x_fill - sec.a
        s, c = r @ sec.t, r @ sec.n
        keep &= ~((s >= -0.5 * l0) & (s <= sec.length + 0.5 * l0) & (c < 0.0) & (c > -thick - l0))
        pts = sec.points(-(np.arange(layers) + 0.5) * l0)
        xs.append(pts)
        us.append(np.broadcast_to(sec.cfg.velocity * sec.n, pts.shape))
    dim = x_fill.shape[1]
    if not xs:
        return keep, np.zeros((0, dim)), np.zeros((0, dim))
    return keep, np.concatenate(xs), np.concatenate(us)


class OpenBoundaries:
    """The case's sections, the buffer rows and the counters (method.md §14)."""

    def __init__(self, case, water_density: float, water_viscosity: float):
        self.sections = sections_of(case) if (case.inflow or case.outflow) else []
        self.l0 = case.particles.l0
        self.thick = case.particles.boundary_layers * self.l0
        self.rho_w, self.eta_w = water_density, water_viscosity
        self.table = np.array([[s.a[0], s.a[1], s.t[0], s.t[1], s.n[0], s.n[1], s.length,
                                0.0 if s.kind == "inflow" else 1.0, s.level, s.surface]
                               for s in self.sections]).reshape(-1, 10)
        m = len(self.sections)
        # counters by section and phase (water, sediment): integers, exact
        self.entered = np.zeros((m, 2), np.int64)
        self.left = np.zeros((m, 2), np.int64)
        self.speed = max((s.cfg.velocity for s in self.sections if s.kind == "inflow"),
                         default=0.0)
        self.rows = np.zeros(0, np.int64)
        self._action = np.zeros(0, np.int8)
        self._where = np.zeros(0, np.int16)

    def __bool__(self) -> bool:
        return bool(self.sections)

    # -- at rebuilds ----------------------------------------------------------------------
    def exchange(self, P) -> bool:
        """Convert, remove and insert (module docstring); True when the rows changed."""
        n = P.n
        if len(self._action) < n:
            self._action = np.zeros(P.capacity, np.int8)
            self._where = np.zeros(P.capacity, np.int16)
        act, where = self._action[:n], self._where[:n]
        todo = _classify(P.x, P.kind, self.table, self.l0, self.thick, act, where)
        changed = False
        if todo:
            kind, phase = P.kind, P.phase
            for code, counter in ((ENTER, self.entered), (TO_BUFFER, self.left),
                                  (LEAVE, self.left)):
                sel = act == code
                if sel.any():
                    np.add.at(counter, (where[sel], phase[sel]), 1)
            kind[act == ENTER] = FLUID
            kind[act == TO_BUFFER] = OUTFLOW
            drop = (act == LEAVE) | (act == DROP)
            if drop.any():
                P.compact(~drop)
                changed = True
        return self._insert(P) or changed

    def _insert(self, P) -> bool:
        """New inflow layers upstream, one spacing behind the upstream-most one."""
        rows = np.nonzero(P.kind == INFLOW)[0]
        xb = P.x[rows]
        added = False
        for sec in self.sections:
            if sec.kind != "inflow":
                continue
            r = xb - sec.a
            s, c = r @ sec.t, r @ sec.n
            mine = (s >= -0.5 * self.l0) & (s <= sec.length + 0.5 * self.l0) & (c < 0.0) \
                & (c > -self.thick - self.l0)
            c_min = float(c[mine].min()) if mine.any() else 0.5 * self.l0
            new = []
            while c_min - self.l0 >= -self.thick - 1e-9 * self.l0:
                c_min -= self.l0
                new.append(c_min)
            if not new:
                continue
            pts = sec.points(np.array(new))
            p = np.zeros(len(pts))
            P.add(pts, INFLOW, WATER, u=sec.cfg.velocity * sec.n, rho=self.rho_w,
                  rho0=self.rho_w, eta=self.eta_w, p=p)
            added = True
        return added

    def refresh_rows(self, P) -> None:
        """The buffer rows after a sort, with each one's mode, surface and normal."""
        kind = P.kind
        rows = np.nonzero((kind == INFLOW) | (kind == OUTFLOW))[0]
        xb = P.x[rows]
        mode = np.zeros(len(rows), np.int8)
        surf = np.full(len(rows), np.nan)
        nrm = np.zeros((len(rows), 2))
        sec_of = np.full(len(rows), -1)
        dist = np.full(len(rows), np.inf)
        is_out = kind[rows] == OUTFLOW
        for k, sec in enumerate(self.sections):
            r = xb - sec.a
            s, c = r @ sec.t, r @ sec.n
            # each buffer row belongs to the nearest section of its kind
            off = np.maximum(np.maximum(-s, s - sec.length), 0.0) + np.abs(
                c - 0.5 * sum(sec.depth_range))
            mine = (is_out == (sec.kind == "outflow")) & (off < dist)
            sec_of[mine], dist[mine] = k, off[mine]
        for k, sec in enumerate(self.sections):
            sel = sec_of == k
            if sec.kind == "inflow":
                hydro = not math.isnan(sec.surface)
                mode[sel] = HYDROSTATIC_IN if hydro else EXTRAPOLATE_IN
                surf[sel] = sec.surface
            else:
                hydro = not math.isnan(sec.level)
                mode[sel] = HYDROSTATIC_OUT if hydro else EXTRAPOLATE_OUT
                surf[sel] = sec.level
            nrm[sel] = sec.n
        self.rows, self.mode, self.surf, self.nrm = rows, mode, surf, nrm

    # -- every step -----------------------------------------------------------------------
    def predict(self, x, u, xs, dt) -> None:
        """The buffers' positions at x* (the predictor leaves them at x^k)."""
        r = self.rows
        xs[r] = x[r] + dt * u[r]

    def state(self, m) -> None:
        """Buffer pressure (and outflow velocity) after the EOS (module docstring)."""
        P, g = m.particles, m.grid
        _buffer_state(m.xs, P.u, P.p, P.rho, P.kind, m.nlist.start, m.nlist.nbr, m.re, m.g,
                      m.dim, g.box, g.periodic, self.rows, self.mode, self.surf, self.nrm)

    def advance(self, x, xs) -> None:
        """x^{k+1} = x* for the buffers."""
        r = self.rows
        x[r] = xs[r]

    # -- checkpoints and reports ----------------------------------------------------------
    def save(self) -> dict:
        return {"entered": self.entered.tolist(), "left": self.left.tolist()}

    def load(self, saved: dict) -> None:
        self.entered[:] = np.asarray(saved["entered"], np.int64).reshape(self.entered.shape)
        self.left[:] = np.asarray(saved["left"], np.int64).reshape(self.left.shape)

    def reset(self) -> None:
        self.entered[:] = 0
        self.left[:] = 0

    def describe(self) -> list[dict]:
        """One entry per section for ``wcmps info`` and the log."""
        out = []
        for k, s in enumerate(self.sections):
            d = {"section": s.key, "start": s.a.tolist(), "end": s.b.tolist(),
                 "normal": s.n.tolist()}
            if s.kind == "inflow":
                d |= {"velocity": s.cfg.velocity, "depth": s.cfg.depth, "phase": s.cfg.phase,
                      "rows": len(s.columns), "discharge_m2_s": s.discharge()}
            else:
                d |= {"level": s.cfg.level}
            out.append(d)
        return out
