"""Geometry fills, wall layers and the penetration guard (method.md §13.1, §13.4)."""

import numpy as np
import pytest

from wcmps.boundaries.walls import WallGuard
from wcmps.case.geometry import build_particles
from wcmps.case.schema import Case
from wcmps.model import Model
from wcmps.particles import DUMMY, FLUID, WALL


def base(**extra):
    d = {"domain": {"min": [-0.3, -0.3], "max": [1.3, 1.3]}, "particles": {"l0": 0.05},
         "physics": {"gravity": [0.0, -9.81], "c0": 10.0}, "time": {"end": 0.01}}
    d.update(extra)
    return Case.model_validate(d)


def test_tank_layers_and_fluid_volume():
    case = base(fluid=[{"min": [0, 0], "max": [0.5, 0.25]}],
                walls=[{"type": "tank", "min": [0, 0], "max": [1, 0.5]}])
    b = build_particles(case)
    f = b.kind == FLUID
    assert f.sum() == 10 * 5  # each particle stands for l0² of the box
    # 4 layers below the floor: the wall layer at -l0/2, dummies below
    xb = b.x[~f]
    assert np.isclose(xb[:, 1].min(), -3.5 * 0.05) and np.isclose(xb[b.kind[~f] == WALL][:, 1].min(), -0.025)
    assert (b.kind == DUMMY).sum() > (b.kind == WALL).sum()
    # open top: no boundary particle above the tank's top
    assert xb[:, 1].max() < 0.5


def test_stacked_fills_of_half_spacings_do_not_overlap():
    """A bed 1.5 l0 deep under water: the lattice point on the bed's top face is left out,
    not laid l0/2 under the water's first row."""
    case = base(fluid=[{"min": [0, 0.075], "max": [0.5, 0.2]},
                       {"min": [0, 0], "max": [0.5, 0.075], "phase": "sediment"}],
                materials={"water": {}, "sediment": {"grain_density": 2650, "packing": 0.6,
                                                      "diameter": 1e-3, "mu1": 0.6, "mu2": 0.7,
                                                      "i0": 0.75, "eta_max": 1.0}})
    b = build_particles(case)
    x = b.x[b.kind == FLUID]
    d = np.sqrt(((x[:, None] - x[None]) ** 2).sum(-1)) + np.eye(len(x))
    assert d.min() > 0.99 * 0.05
    assert (b.phase[b.kind == FLUID] == 1).sum() == 10 * 1  # one row of the 1.5


def test_jitter_moves_the_fill_within_its_bound_the_same_in_every_build():
    """particles.jitter moves each fill particle by at most jitter·l0 along each axis, the
    walls not at all; the same seed gives the same start, another seed another one."""
    fill = {"fluid": [{"min": [0, 0], "max": [0.5, 0.25]}],
            "walls": [{"type": "tank", "min": [0, 0], "max": [1, 0.5]}]}
    lattice = build_particles(base(**fill))
    def jittered(seed):
        return build_particles(base(particles={"l0": 0.05, "jitter": 0.2, "jitter_seed": seed},
                                    **fill))
    a, b, c = jittered(0), jittered(0), jittered(1)
    f = lattice.kind == FLUID
    d = np.abs(a.x - lattice.x)
    assert d[~f].max() == 0.0
    assert 0.9 * 0.2 * 0.05 < d[f].max() <= 0.2 * 0.05
    np.testing.assert_array_equal(a.x, b.x)
    assert np.abs(c.x - a.x)[f].max() > 0.0


def test_polygon_fluid_and_polyline_wall():
    case = base(fluid=[{"shape": "polygon", "vertices": [[0, 0], [0.6, 0], [0, 0.6]]}],
                walls=[{"type": "polyline", "points": [[-0.05, 0.0], [1.0, 0.0]], "side": "right"}])
    b = build_particles(case)
    f = b.kind == FLUID
    assert 60 < f.sum() < 80  # about the triangle's area / l0² = 72
    assert np.all(b.x[~f][:, 1] < 0)  # solid on the right of a left-to-right line: below it


def test_guard_reflects_crossing_particles():
    case = base(walls=[{"type": "tank", "min": [0, 0], "max": [1, 1]},
                       {"type": "box", "min": [0.4, 0.0], "max": [0.6, 0.2]},
                       {"type": "polyline", "points": [[0.7, 0.5], [0.9, 0.5]]}])
    g = WallGuard(case.walls, 2, 4 * 0.05)
    x = np.array([[0.2, -0.01], [0.45, 0.1], [0.8, 0.49], [0.8, 0.7]])
    u = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
    hits = g.apply(x, u, np.arange(4))
    assert hits == 3
    np.testing.assert_allclose(x[0], [0.2, 0.01]) and np.testing.assert_allclose(u[0], [0, 1])
    np.testing.assert_allclose(x[1], [0.35, 0.1]) and np.testing.assert_allclose(u[1], [-1, 0])
    # right side of a left-to-right polyline is below it: a particle below was inside the solid
    np.testing.assert_allclose(x[2], [0.8, 0.51]) and np.testing.assert_allclose(u[2], [0, 1])
    np.testing.assert_allclose(x[3], [0.8, 0.7])


def test_the_guard_watches_every_particle_that_can_reach_a_wall():
    """The guard runs on the moving rows with a wall or dummy particle in their list
    (``walls.near_walls``): every fluid particle nearer to a wall particle than the list's
    reach is one of them, and the others are not."""
    from wcmps.case.loader import load_case
    from conftest import CASES
    m = Model(load_case(CASES / "koshizuka_oka.toml", overrides=["particles.l0=0.0146"]))
    for _ in range(50):
        m.step()
    P, xb = m.particles, m.nlist.x_built  # the rows and positions of the last build
    fluid = np.flatnonzero(P.kind == FLUID)
    solid = xb[P.kind != FLUID]
    d = np.sqrt(((xb[fluid, None, :] - solid[None, :, :]) ** 2).sum(-1)).min(1)
    listed = d < m.nlist.re + m.nlist.skin
    near = set(m.guard_rows.tolist())
    assert 0 < len(near) < len(fluid)
    assert {int(i) for i in fluid[listed]} == near
    assert d[np.isin(fluid, m.guard_rows)].max() < m.re + m.nlist.skin


@pytest.mark.parametrize("option", ["physics.wall_pressure=eos_copy", "physics.wall_velocity=free_slip"])
def test_wall_options_run_and_eos_copy_gives_full_wall_density(option):
    from conftest import CASES
    from wcmps.case.loader import load_case

    m = Model(load_case(CASES / "hydrostatic.toml", [option.replace("=", "='") + "'",
                                                      "particles.l0=0.02"]))
    for _ in range(20):
        m.step()
    P = m.particles
    w = P.kind == WALL
    # a wall-layer particle under the water sees fluid above and dummies below: n ≈ n0
    under = w & (P.x[:, 1] < 0) & (P.x[:, 0] > 0.1) & (P.x[:, 0] < 0.3)
    assert np.allclose(P.nd[under] / m.n0, 1.0, atol=0.05)
    assert np.isfinite(P.p).all() and (P.p[under] > 0).all()
