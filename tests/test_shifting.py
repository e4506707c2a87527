"""Particle shifting (physics/shifting.py): nothing on a lattice, back towards the site of a
displaced particle, along the surface only at a free surface, nothing at the water–sediment
interface or at rest."""

import numpy as np
import pytest

from wcmps.case.loader import case_from_dict
from wcmps.model import Model
from wcmps.operators import number_density
from wcmps.particles import FLUID
from wcmps.physics.shifting import shifts

L0 = 0.01
DT = 1e-3


def _model(top=None, shifting="fickian", sediment_above=None):
    """A layer 20 l0 wide (periodic in x), on a floor, 16 l0 deep; ``top`` None fills the
    whole box up to a lid (no free surface), else the fill ends at that height.
    ``sediment_above``: the fill above that height is sediment."""
    h = 16 * L0
    fills = [{"min": [0.0, 0.0], "max": [0.2, top or h]}]
    walls = [{"type": "box", "min": [0.0, -4 * L0], "max": [0.2, 0.0]}]
    if top is None:
        walls.append({"type": "box", "min": [0.0, h], "max": [0.2, h + 4 * L0]})
    materials = {}
    if sediment_above is not None:
        fills = [{"min": [0.0, 0.0], "max": [0.2, sediment_above]},
                 {"min": [0.0, sediment_above], "max": [0.2, top or h], "phase": "sediment"}]
        materials = {"sediment": {"diameter": 1e-3, "mu1": 0.4, "mu2": 0.6, "eta_max": 10.0}}
    return Model(case_from_dict({
        "domain": {"min": [0.0, -4 * L0], "max": [0.2, h + 5 * L0], "periodic": [True, False]},
        "particles": {"l0": L0},
        "physics": {"gravity": [0.0, -9.81], "c0": 10.0, "shifting": shifting},
        "materials": materials,
        "time": {"end": 0.1},
        "fluid": fills,
        "walls": walls,
        "output": {"progress": False},
    }))


def _shifts(m, u, coefficient=2.0, surface=None):
    """δr of every fluid particle at velocity ``u`` (one vector for all), Δt = DT, with the
    number density of the present positions; the free surface where Σ W < ``surface``
    (default β n0)."""
    P, g = m.particles, m.grid
    P.u[:] = 0.0
    P.u[P.kind == FLUID] = u
    m.rebuild()
    P.nd[:] = m.n_const + P.noff + number_density(P.x, m.nlist.start, m.nlist.nbr, m.re,
                                                  m.dim, g.box, g.periodic)
    dr = np.zeros_like(P.x)
    if surface is None:
        surface = m.case.physics.beta * m.n0
    shifts(m.fluid_rows, P.x, P.u, P.kind, P.phase, P.nd, P.noff, m.nlist.start, m.nlist.nbr,
           m.re, m.n0, surface, m.dim, g.box, g.periodic, coefficient, DT, dr,
           np.zeros(P.n, np.uint8))
    return dr


def test_a_lattice_is_not_shifted():
    """On the square lattice between two walls ∇C vanishes at every fluid particle, next to
    the walls too (they fill the support): no shift beyond rounding."""
    m = _model()
    dr = _shifts(m, [1.0, 0.5])
    assert np.abs(dr).max() < 1e-12 * L0


def test_a_displaced_particle_is_shifted_back_towards_its_site():
    """A particle moved by ε off its site in the middle of the lattice is shifted back,
    by 0.52 A (|u| Δt / l0) ε (∇C = 0.26 ε/l0² with r_e = 4 l0, the module docstring), and
    not beyond its site; its neighbours are pushed the other way or not at all."""
    m = _model()
    P = m.particles
    f = np.flatnonzero(P.kind == FLUID)
    centre = f[np.argmin(np.hypot(P.x[f, 0] - 0.105, P.x[f, 1] - 0.085))]
    eps = np.array([0.02, -0.01]) * L0  # small: ∇C linear in ε
    P.x[centre] += eps
    dr = _shifts(m, [2.0, 0.0])
    step = 2.0 * DT / L0
    np.testing.assert_allclose(dr[centre], -0.52 * 2.0 * step * eps, rtol=0.01)
    assert np.linalg.norm(dr[centre]) < np.linalg.norm(eps)


def test_at_rest_nothing_is_shifted():
    m = _model()
    P = m.particles
    rng = np.random.default_rng(1)
    f = P.kind == FLUID
    P.x[f] += rng.uniform(-0.1, 0.1, (f.sum(), 2)) * L0
    assert np.abs(_shifts(m, [0.0, 0.0])).max() == 0.0
    assert np.abs(_shifts(m, [1.0, 0.0])).max() > 1e-3 * DT  # the disorder is there


def test_at_a_free_surface_the_shift_is_along_it():
    """A jittered layer 10 l0 deep with a free surface, shifted 200 times at a speed that
    carries each particle 2 l0: the number density of the rows below 5 l0 evens out (its
    spread falls to 0.15 of the start), and the top stays where it was (within 0.05 l0);
    shifting down ∇C without the surface rule pushes the top rows out (the support is cut
    there): 1.8 l0 up."""
    def run(rule):
        m = _model(top=10 * L0)
        P = m.particles
        f = np.flatnonzero(P.kind == FLUID)
        rng = np.random.default_rng(2)
        P.x[f] += rng.uniform(-0.1, 0.1, (len(f), 2)) * L0
        low = f[P.x[f, 1] < 5 * L0]
        top0 = np.sort(P.x[f, 1])[-20:].mean()
        spread = []
        for _ in range(200):
            # without the rule: no particle counts as at the surface
            dr = _shifts(m, [0.1, 0.0], surface=None if rule else 0.0)
            spread.append(P.nd[low].std())
            P.x[f] += dr[f]
        return np.sort(P.x[f, 1])[-20:].mean() - top0, spread[-1] / spread[0]

    rise, spread = run(True)
    assert abs(rise) < 0.05 * L0
    assert spread < 0.3
    rise_without, _ = run(False)
    assert rise_without > 0.5 * L0


def test_next_to_the_other_phase_nothing_is_shifted():
    """Sediment over water (a test geometry, not a physical one): the particles within r_e
    of the interface keep their places; those further away are shifted."""
    m = _model(sediment_above=8 * L0)
    P = m.particles
    f = np.flatnonzero(P.kind == FLUID)
    rng = np.random.default_rng(3)
    P.x[f] += rng.uniform(-0.1, 0.1, (len(f), 2)) * L0
    dr = _shifts(m, [1.0, 0.0])
    band = np.abs(P.x[f, 1] - 8 * L0) < 3 * L0  # the other phase within r_e - jitter
    assert np.abs(dr[f[band]]).max() == 0.0
    far = (np.abs(P.x[f, 1] - 8 * L0) > 4.5 * L0) & (P.x[f, 1] > 4.5 * L0) & (P.x[f, 1] < 11.5 * L0)
    assert (np.hypot(*dr[f[far]].T) > 0).all()


def test_the_shift_is_at_most_the_particles_advection():
    m = _model(top=10 * L0)
    P = m.particles
    f = P.kind == FLUID
    rng = np.random.default_rng(4)
    P.x[f] += rng.uniform(-0.3, 0.3, (f.sum(), 2)) * L0
    dr = _shifts(m, [1.0, 0.0], coefficient=50.0)
    assert np.hypot(*dr.T).max() == pytest.approx(1.0 * DT, rel=1e-9)
