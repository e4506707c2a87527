"""The log-law wall (method.md §13.5): the law itself, and the stress it puts on a wall."""

import math

import numpy as np
import pytest

from conftest import CASES
from wcmps.boundaries.wall_law import KAPPA, Y_SUBLAYER, friction_velocity
from wcmps.case.loader import load_case
from wcmps.model import Model
from wcmps.particles import FLUID

NU = 1e-6


@pytest.mark.parametrize("ut,y", [(0.5, 0.005), (2.0, 0.0036), (0.05, 0.01), (3.0, 0.001)])
def test_smooth_law_is_solved(ut, y):
    s = friction_velocity(ut, y, NU, False, 0.0)
    yplus = y * s / NU
    assert yplus > Y_SUBLAYER
    assert ut / s == pytest.approx(math.log(9.8 * yplus) / KAPPA, rel=1e-10)


def test_smooth_law_meets_the_viscous_sublayer_continuously():
    y = 0.001
    # u_t where the sublayer's y+ = y sqrt(ν u_t / y)/ν reaches the edge
    ut_edge = Y_SUBLAYER**2 * NU / y
    below = friction_velocity(ut_edge * (1 - 1e-9), y, NU, False, 0.0)
    above = friction_velocity(ut_edge * (1 + 1e-9), y, NU, False, 0.0)
    assert below == pytest.approx(above, rel=1e-6)
    slow = friction_velocity(0.1 * ut_edge, y, NU, False, 0.0)
    assert slow == pytest.approx(math.sqrt(NU * 0.1 * ut_edge / y), rel=1e-14)


def test_rough_law_and_its_floor():
    ut, ks = 1.0, 2.5e-3
    assert friction_velocity(ut, 0.01, NU, True, ks) == pytest.approx(KAPPA / math.log(120.0))
    # below y = e k_s / 30 the logarithm is held at 1
    assert friction_velocity(ut, 1e-4, NU, True, ks) == pytest.approx(KAPPA)
    assert friction_velocity(0.0, 0.01, NU, True, ks) == 0.0


def _channel(law, extra=()):
    """Water sliding at 1 m/s between two plates, periodic along x, no gravity."""
    return Model(load_case(CASES / "poiseuille.toml", [
        "materials.water.density=1000.0", "materials.water.viscosity=1e-3",
        "physics.gravity=[0.0, 0.0]", "physics.c0=20.0", "fluid=[{min=[0.0,-0.5],max=[0.8,0.5],velocity=[1.0,0.0]}]",
        f"physics.wall_law='{law}'", *extra]))


def _momentum(m):
    P = m.particles
    f = P.kind[: P.n] == FLUID
    return float((P.rho[: P.n][f] * m.l0**2 * P.u[: P.n, 0][f]).sum())


def _first_step(law, extra=()):
    """(momentum lost, Δt, first-row slow-down, model) over the first step of _channel."""
    m = _channel(law, extra)
    before, dt = _momentum(m), m.dt
    m.step()
    P = m.particles
    fluid = P.kind[: P.n] == FLUID
    first = np.abs(np.abs(P.x[: P.n, 1][fluid]) - (0.5 - m.l0 / 2)) < 1e-3 * m.l0
    assert first.sum() == 2 * 16
    return before - _momentum(m), dt, 1.0 - P.u[: P.n, 0][fluid][first], m


@pytest.mark.parametrize("law,extra", [("smooth", ()), ("rough", ("physics.wall_roughness=0.002",))])
def test_channel_loses_momentum_at_the_wall_stress(law, extra):
    """Over the first step the first row (y = l0/2) slows by Δt u_*²/l0 with u_* from the
    law, nothing left of its viscous wall, and the channel's x-momentum per unit depth falls
    by 2 ρ u_*² L Δt, the stress of both plates over their length, plus the viscous wall
    terms of the rows beyond l0, which keep them (taken from the run without the law).
    To 1e-5: the corrector's pressure force on the lattice that the slower first row has
    sheared by Δt² u_*²/l0 ≈ 1e-9 m changes them by 4e-7 (after the predictor and the law
    the first row's slow-down matches to 1e-12)."""
    lost, dt, slow, m = _first_step(law, extra)
    lost_visc, dt_visc, slow_visc, _ = _first_step("none")
    assert dt == dt_visc
    s = friction_velocity(1.0, m.l0 / 2, NU, law == "rough", 0.002)
    np.testing.assert_allclose(slow, dt * s * s / m.l0, rtol=1e-5)
    beyond = lost_visc - 1000.0 * m.l0**2 * slow_visc.sum()
    assert 0.0 < beyond < 0.01 * lost
    assert lost == pytest.approx(2 * 1000.0 * s * s * 0.8 * dt + beyond, rel=1e-5)


def test_viscous_wall_loses_far_less():
    lost, dt, _, m = _first_step("none")
    s = friction_velocity(1.0, m.l0 / 2, NU, False, 0.0)
    assert lost < 0.05 * 2 * 1000.0 * s * s * 0.8 * dt


def _surface(p, tanks=(), open_top=(), boxes=(), segs=()):
    from wcmps.boundaries.wall_law import nearest_surface

    def corners(bs):
        a = np.zeros((len(bs), 2, 3))
        for k, (lo, hi) in enumerate(bs):
            a[k, 0, :2], a[k, 1, :2] = lo, hi
        return a

    x = np.zeros((1, 3))
    x[0, :2] = p
    return nearest_surface(x, 0, 2, corners(tanks), np.array(open_top, dtype=np.bool_),
                           corners(boxes), np.array(segs, float).reshape(-1, 5))


@pytest.mark.parametrize("p,walls,expected", [
    ((0.3, 0.1), dict(tanks=[((0, 0), (1, 1))], open_top=[False]), (0.1, 0, 1)),
    ((0.5, 0.97), dict(tanks=[((0, 0), (1, 1))], open_top=[False]), (0.03, 0, -1)),
    ((0.5, 0.97), dict(tanks=[((0, 0), (1, 1))], open_top=[True]), (0.5, 1, 0)),
    ((0.3, 0.1), dict(boxes=[((0, 0), (0.2, 0.2))]), (0.1, 1, 0)),
    ((0.3, 0.3), dict(boxes=[((0, 0), (0.2, 0.2))]), (0.1 * 2**0.5, 2**-0.5, 2**-0.5)),
    ((0.5, 0.2), dict(segs=[(0, 0, 1, 0, 1.0)]), (0.2, 0, 1)),      # solid on the right: below
    ((0.5, -0.2), dict(segs=[(0, 0, 1, 0, -1.0)]), (0.2, 0, -1)),   # solid on the left: above
    ((1.3, 0.4), dict(segs=[(0, 0, 1, 0, 1.0)]), (0.5, 0.6, 0.8)),  # beyond the end
])
def test_nearest_wall_surface_and_its_normal_into_the_fluid(p, walls, expected):
    d, nx, ny, nz = _surface(p, **walls)
    assert (d, nx, ny, nz) == pytest.approx((*expected, 0.0))


def test_no_surface_from_the_solid_side():
    assert _surface((0.5, -0.2), segs=[(0, 0, 1, 0, 1.0)])[0] == np.inf
    assert _surface((1.5, 0.5), tanks=[((0, 0), (1, 1))], open_top=[False])[0] == np.inf


def test_a_particle_on_a_tank_floor_stays_finite():
    """y = 0 (on a tank's inner face, where the guard puts particles back): the laws divide
    by y; the distance is held at 1e-6 l0 [C], where the stress removes the tangential
    speed within the step, the laws' own limit as y → 0."""
    m = Model(load_case(CASES / "hydrostatic.toml", [
        "physics.gravity=[0.0, 0.0]", "physics.wall_law='smooth'",
        "fluid=[{min=[0.0,0.0],max=[0.4,0.2],velocity=[1.0,0.0]}]"]))
    P = m.particles
    fluid = np.nonzero(P.kind[: P.n] == FLUID)[0]
    low = fluid[np.argmin(P.x[fluid, 1] + 1e-3 * np.abs(P.x[fluid, 0] - 0.2))]
    P.x[low, 1] = 0.0  # on the floor's surface
    pid = int(P.id[low])
    m.step()
    P = m.particles
    assert np.isfinite(P.u[: P.n]).all() and np.isfinite(P.x[: P.n]).all()
    k = int(np.nonzero(P.id[: P.n] == pid)[0][0])  # the step may have sorted the rows
    assert abs(P.u[k, 0]) < 0.2  # its 1 m/s along the floor is (nearly all) gone
