"""The still bed (physics/still_bed.py): which grains it holds, that they stay put while the
rest of the step goes on around them, and that they wake when the bed above them goes."""

import numpy as np
import pytest

from conftest import CASES
from wcmps.case.loader import load_case
from wcmps.errors import CaseError
from wcmps.model import Model
from wcmps.particles import FLUID, SEDIMENT, WATER

DEPTH = 0.045  # below the top row's centre of static_bed's 10-row bed at l0 = 1 cm


SPEED = 1e-3


def _bed(*sets):
    """static_bed after one step with the marks set: a mean over 1e-6 s is the velocity."""
    case = load_case(CASES / "static_bed.toml",
                     overrides=["particles.l0=0.01", f"physics.still_bed_depth={DEPTH}",
                                f"physics.still_bed_speed={SPEED}",
                                "physics.still_bed_time=1e-6", *sets])
    m = Model(case)
    m.step()
    m.particles.u_mean[:] = 0.0  # as if at rest: the depth and the neighbours decide
    m.rebuild()
    return m


def _expected_marks(m):
    """The rule, computed apart: sediment deeper than DEPTH below the highest C > 0.5 grain
    of its column, no neighbour within the list's reach other than sediment and walls, and
    a mean speed below SPEED of its own and of its sediment neighbours."""
    P = m.particles
    sed = (P.kind == FLUID) & (P.phase == SEDIMENT)
    col = m.effective_pressure.columns(P.x)
    top = np.full(col.max() + 1, -np.inf)
    bed = sed & (P.conc > 0.5)
    np.maximum.at(top, col[bed], P.x[bed, 1])
    deep = sed & (top[col] - P.x[:, 1] > DEPTH)
    d2 = ((P.x[:, None, :] - P.x[None, :, :]) ** 2).sum(-1)
    near = d2 < (m.nlist.re + m.nlist.skin) ** 2
    np.fill_diagonal(near, False)
    other = ((P.kind == FLUID) & (P.phase != SEDIMENT)) | (P.kind > 2)  # water, buffers
    fast = sed & (np.sqrt((P.u_mean**2).sum(1)) >= SPEED)
    np.fill_diagonal(near, True)
    return deep & ~(near & (other | fast)[None, :]).any(1)


def test_the_marks_are_the_deep_grains_with_only_sand_around():
    m = _bed()
    P = m.particles
    expected = _expected_marks(m)
    assert 0 < expected.sum() < ((P.kind == FLUID) & (P.phase == SEDIMENT)).sum()
    np.testing.assert_array_equal(P.still.astype(bool), expected)
    # the step integrates the others only
    assert set(m.moving_rows.tolist()) == set(np.flatnonzero((P.kind == FLUID) & ~expected))


def test_a_grain_that_moves_keeps_itself_and_its_neighbours_awake():
    """An awake grain just above the still ones, its mean speed just over the limit: the
    still grains around it wake at the next build (and it stays awake)."""
    m = _bed()
    P = m.particles
    awake = np.flatnonzero((P.kind == FLUID) & (P.phase == SEDIMENT) & (P.still == 0))
    d = np.sqrt(((P.x[awake, None, :] - P.x[None, P.still == 1, :]) ** 2).sum(-1))
    k = awake[np.argmax((d < m.re).sum(1))]  # the one with the most still grains around
    P.u_mean[k] = [0.8 * SPEED, 0.7 * SPEED]  # |ū| = 1.06 SPEED
    still_before = int(P.still.sum())
    m.rebuild()
    P = m.particles
    expected = _expected_marks(m)
    np.testing.assert_array_equal(P.still.astype(bool), expected)
    k = np.flatnonzero(np.sqrt((P.u_mean**2).sum(1)) > SPEED)
    assert len(k) == 1 and not P.still[k[0]]
    near = np.sqrt(((P.x - P.x[k[0]]) ** 2).sum(1)) < m.re
    assert not P.still[near].any() and P.still.sum() < still_before


def test_still_grains_stay_put_while_the_rest_moves():
    # a speed limit no grain reaches: the marks stay those of the depth
    m = _bed("physics.gravity_ramp=0.0", "time.relaxation=0.0", "physics.still_bed_speed=10.0")
    P = m.particles
    ids = P.id[P.still == 1].copy()
    x0 = {int(i): P.x[k].copy() for k, i in enumerate(P.id)}
    for _ in range(40):
        m.step()
    P = m.particles
    still = P.still == 1
    assert set(P.id[still].tolist()) == set(ids.tolist())  # the bed does not change
    for k in np.flatnonzero(still):
        np.testing.assert_array_equal(P.x[k], x0[int(P.id[k])])
    assert np.all(P.u[still] == 0.0) and np.all(P.e_mag[still] == 0.0)
    np.testing.assert_array_equal(m.xs[still], P.x[still])  # n and p where they are
    assert np.all(P.eta[still] == m.sediment.eta_max)
    moved = np.array([np.abs(P.x[k] - x0[int(P.id[k])]).max() for k in m.moving_rows])
    assert (moved > 0.0).mean() > 0.9
    assert np.isfinite(P.p[still]).all() and (P.p[still] > 0.0).all()  # it carries the bed


def test_grains_wake_when_the_bed_above_them_is_gone():
    """The sand above the still grains of a band of columns turned into water: at the next
    build those grains are no longer deep (or see water) and wake, from rest."""
    m = _bed()
    P = m.particles
    before = P.still.astype(bool).copy()
    band = (P.x[:, 0] > 0.1) & (P.x[:, 0] < 0.2)
    P.phase[band & (P.phase == SEDIMENT) & (P.kind == FLUID) & (P.x[:, 1] > 0.05)] = WATER
    m.update_materials()
    ids_before = set(P.id[before].tolist())
    m.rebuild()
    P = m.particles
    np.testing.assert_array_equal(P.still.astype(bool), _expected_marks(m))
    woken = [k for k in range(P.n) if int(P.id[k]) in ids_before and not P.still[k]]
    assert woken and np.all(P.u[woken] == 0.0)
    assert all(0.05 < P.x[k, 0] < 0.25 for k in woken)  # under the band, and only there


def test_a_still_bed_without_sediment_is_refused():
    case = load_case(CASES / "hydrostatic.toml", overrides=["physics.still_bed_depth=0.1"])
    with pytest.raises(CaseError, match="physics.still_bed_depth"):
        Model(case)


def test_a_snapshot_shows_the_still_grains():
    from wcmps.simulation import particle_fields
    m = _bed()
    assert particle_fields(m)["still"] is not None
    np.testing.assert_array_equal(particle_fields(m)["still"], m.particles.still)
    assert "still" not in particle_fields(Model(load_case(CASES / "static_bed.toml")))
