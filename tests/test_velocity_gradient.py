"""The velocity gradient of the strain rate (method.md §4.4, §7): the operator as written, or
renormalised by the moment matrix (``physics.velocity_gradient = "corrected"``), on the
particles of a model and through the sweep the step runs (``Model.update_materials``)."""

import numpy as np
import pytest

from wcmps.case.loader import case_from_dict
from wcmps.model import Model
from wcmps.particles import FLUID

L0 = 0.1


def _block(dim, gradient, jitter, seed=3):
    """A block of water 12 l0 on a side, no walls, every particle moved by up to ``jitter``
    l0 at random, and the linear field u = A x with a general A (shear, stretch and rotation).
    Returns the model, A, and which particles lie deeper than r_e inside the block."""
    side = 12 * L0
    lo, hi = [-L0] * dim, [side + L0] * dim
    m = Model(case_from_dict({
        "domain": {"min": lo, "max": hi},
        "particles": {"l0": L0},
        "physics": {"gravity": [0.0] * dim, "c0": 20.0, "velocity_gradient": gradient},
        "materials": {"water": {"viscosity": 0.5}},
        "time": {"end": 0.1},
        "fluid": [{"min": [0.0] * dim, "max": [side] * dim}],
        "output": {"progress": False},
    }))
    P = m.particles
    rng = np.random.default_rng(seed)
    P.x[:, :dim] += rng.uniform(-jitter, jitter, (P.n, dim)) * L0
    A = np.array([[0.3, 2.0, -0.4], [0.5, -0.7, 0.9], [-1.1, 0.2, 0.4]])[:dim, :dim]
    P.u[:, :dim] = P.x[:, :dim] @ A.T
    m.force_rebuild = True
    m.rebuild()
    m.update_materials(for_output=True)
    inner = np.all((P.x[:, :dim] > m.re) & (P.x[:, :dim] < side - m.re), axis=1)
    return m, A, inner & (P.kind == FLUID)


def _exact(A):
    """|E| = sqrt(½ E:E) of u = A x (§7)."""
    E = 0.5 * (A + A.T)
    return np.sqrt(0.5 * np.sum(E * E))


@pytest.mark.parametrize("dim", [2, 3])
def test_the_corrected_gradient_is_exact_for_a_linear_field_on_a_disordered_arrangement(dim):
    """With every particle displaced by up to 0.1 l0 the operator as written misses |E| of a
    linear field by percents; renormalised by M it is exact to rounding at every particle
    with a full support, in 2D and 3D (the 3 × 3 inverse by cofactors)."""
    m, A, inner = _block(dim, "corrected", 0.1)
    e = m.particles.e_mag[inner]
    np.testing.assert_allclose(e, _exact(A), rtol=1e-10)
    plain, _, _ = _block(dim, "standard", 0.1)
    err = np.abs(plain.particles.e_mag[inner] / _exact(A) - 1)
    assert err.max() > 0.01


@pytest.mark.parametrize("dim", [2, 3])
def test_the_corrected_gradient_keeps_the_operator_as_written_at_a_free_surface(dim):
    """Where the support is cut by the surface (M's smallest eigenvalue below 0.9: the
    outermost two layers of a lattice) the corrected copy gives the operator as written (to
    rounding: the compiler orders the two copies' sums differently); on the lattice's inside
    both are exact."""
    m, A, inner = _block(dim, "corrected", 0.0)
    plain, _, _ = _block(dim, "standard", 0.0)
    P, Q = m.particles, plain.particles
    side = 12 * L0
    outer = np.any((P.x[:, :dim] < L0) | (P.x[:, :dim] > side - L0), axis=1)
    assert outer.sum() > 0
    np.testing.assert_allclose(P.e_mag[outer], Q.e_mag[outer], rtol=1e-14)
    assert np.abs(P.e_mag[outer] / _exact(A) - 1).max() > 0.1
    np.testing.assert_allclose(P.e_mag[inner], _exact(A), rtol=1e-10)
    np.testing.assert_allclose(Q.e_mag[inner], _exact(A), rtol=1e-10)


@pytest.mark.parametrize("dim", [2, 3])
def test_the_correction_switches_on_the_smallest_eigenvalue_of_the_moment_matrix(dim):
    """``renormalised`` applies M⁻¹ exactly where M's smallest eigenvalue (numpy's) is at
    least MOMENT_MIN, and returns G itself elsewhere; where applied, M·result = G."""
    from wcmps.operators import MOMENT_MIN, renormalised

    rng = np.random.default_rng(11)
    g = tuple(rng.normal(size=9)) if dim == 3 else (0.3, -1.2, 0.0, 0.8, 0.5, 0.0, 0.0, 0.0, 0.0)
    seen = set()
    for _ in range(400):
        B = rng.normal(size=(dim, dim))
        M = np.eye(dim) + rng.uniform(0.0, 0.12) * (B + B.T)
        full = np.eye(3)
        full[:dim, :dim] = M
        m6 = (full[0, 0], full[0, 1], full[0, 2], full[1, 1], full[1, 2], full[2, 2])
        out = np.array(renormalised(g, m6, dim)).reshape(3, 3)
        on = np.linalg.eigvalsh(M)[0] >= MOMENT_MIN
        seen.add(on)
        if on:
            np.testing.assert_allclose(full @ out, np.array(g).reshape(3, 3), atol=1e-12)
        else:
            assert tuple(out.ravel()) == g
    assert seen == {True, False}


@pytest.mark.parametrize("gradient", ["standard", "corrected"])
def test_rows_slid_over_one_another_keep_the_shear_rate_only_with_the_corrected_gradient(gradient):
    """The incline case (validation/incline.py) with its rows slid along the slope by
    different fractions of l0, as a sheared layer's rows are, at the exact Bagnold profile:
    the operator as written gives the whole bulk a shear rate 2|E| 1.5 % low, which μ(I)
    near μ1 turns into a flow about 15 % too slow; the corrected gradient gives it to 0.3 %
    (the profile is not linear over a support: its curvature, largest near the top, is what
    is left)."""
    import math

    from wcmps.case.loader import load_case
    from wcmps.validation import incline
    from wcmps.validation.registry import cases_dir

    theta, h = incline.RUNS[0]
    base = load_case(cases_dir() / "granular_incline.toml")
    l0, sed = base.particles.l0, base.materials.sediment
    m = Model(load_case(cases_dir() / "granular_incline.toml",
                        [f"physics.velocity_gradient='{gradient}'"]
                        + incline.overrides(theta, h, l0, 1.0, sed)))
    P = m.particles
    f = P.kind == FLUID
    row = np.floor(P.x[:, 1] / l0).astype(int)
    P.x[:, 0] = np.where(f, P.x[:, 0] + (0.37 * row % 1.0) * l0, P.x[:, 0]) % incline.LENGTH
    y = P.x[:, 1]
    P.u[:, 0] = np.where(f, incline.bagnold(y, h, math.radians(theta), sed), 0.0)
    m.force_rebuild = True
    m.rebuild()  # sorts the rows: read them again after it
    m.update_materials()
    f, y = P.kind == FLUID, P.x[:, 1]
    bulk = f & (y > 3 * l0) & (y < h - 5 * l0)
    i = incline.inertial_number(math.radians(theta), sed.mu1, sed.mu2, sed.i0)
    p = sed.packing * sed.grain_density * 9.81 * math.cos(math.radians(theta)) * (h - y[bulk])
    ratio = 2 * P.e_mag[bulk] / (i / sed.diameter * np.sqrt(p / sed.grain_density))
    if gradient == "corrected":
        assert np.abs(ratio - 1).max() < 0.004
    else:
        assert ratio.max() < 0.99
