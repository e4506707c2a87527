"""Operators on perfect lattices (method.md §2, §4): exact identities and the n0/λ table."""

import numpy as np
import pytest

from wcmps.kernel import lattice_constants
from wcmps.neighbors import NeighborList, make_grid
from wcmps import operators as op


@pytest.mark.parametrize("dim,re,n0,lam", [(2, 2.1, 0.7146, 1.1968), (2, 3.1, 2.2414, 1.8441),
                                           (2, 4.0, 4.1983, 2.7345), (3, 3.2, 6.1157, 2.4621)])
def test_lattice_constants_match_method_table(dim, re, n0, lam):
    c = lattice_constants(0.5, re * 0.5, dim)
    assert c.n0 == pytest.approx(n0, abs=1e-4)
    assert c.lam / 0.25 == pytest.approx(lam, abs=1.5e-4)


def lattice(dim, k, l0):
    ax = (np.arange(k) + 0.5) * l0
    g = np.meshgrid(*([ax] * dim), indexing="ij")
    return np.stack([a.ravel() for a in g], 1)


@pytest.mark.parametrize("dim,re_over", [(2, 4.0), (2, 2.1), (3, 3.2)])
def test_gradient_laplacian_exact_on_lattice(dim, re_over):
    l0 = 0.1
    k = 14 if dim == 2 else 10
    x = lattice(dim, k, l0)
    re = re_over * l0
    c = lattice_constants(l0, re, dim)
    grid = make_grid([0.0] * dim, [k * l0] * dim, [False] * dim, re)
    nl = NeighborList(grid, re, 0.0)
    nl.build(x, np.zeros(len(x), np.uint8))
    box, per = grid.box, grid.periodic
    centre = np.all(np.abs(x - k * l0 / 2) < k * l0 / 2 - re - l0, axis=1)
    assert centre.sum() > 4
    # ∇x = I
    for d in range(dim):
        g = op.gradient(x, x[:, d].copy(), nl.start, nl.nbr, re, c.n0, dim, box, per)
        expect = np.zeros(dim)
        expect[d] = 1.0
        np.testing.assert_allclose(g[centre], np.broadcast_to(expect, g[centre].shape), atol=1e-12)
    # ∇·x = D, velocity gradient of u = x is I
    div = op.divergence(x, x, nl.start, nl.nbr, re, c.n0, dim, box, per)
    np.testing.assert_allclose(div[centre], dim, rtol=1e-12)
    G = op.velocity_gradient(x, x, np.zeros(len(x), np.uint8), nl.start, nl.nbr, re, c.n0, dim, box,
                             per, False)
    np.testing.assert_allclose(G[centre], np.broadcast_to(np.eye(dim), G[centre].shape), atol=1e-12)
    # ∇²|x|² = 2D with the discrete λ
    lap = op.laplacian(x, (x**2).sum(1), nl.start, nl.nbr, re, c.n0, c.lam, dim, box, per)
    np.testing.assert_allclose(lap[centre], 2 * dim, rtol=1e-12)
    # number density of a full-support particle is n0
    nd = op.number_density(x, nl.start, nl.nbr, re, dim, box, per)
    np.testing.assert_allclose(nd[centre], c.n0, rtol=1e-12)


def test_continuous_lambda_would_be_wrong():
    """The continuous λ = r_e²/7 makes the viscous term ~20 % too strong at r_e = 4 l0 (§2)."""
    c = lattice_constants(1.0, 4.0, 2)
    assert 16 / 7 / c.lam == pytest.approx(0.836, abs=0.01)


def test_strain_rate_of_simple_shear_is_half_the_shear_rate():
    """u = (γ̇ y, 0): |E| = sqrt(½ E:E) = γ̇/2 (method.md §7)."""
    l0, k, re, gd = 0.1, 14, 0.4, 3.0
    x = lattice(2, k, l0)
    c = lattice_constants(l0, re, 2)
    grid = make_grid([0.0, 0.0], [k * l0] * 2, [False, False], re)
    nl = NeighborList(grid, re, 0.0)
    nl.build(x, np.zeros(len(x), np.uint8))
    u = np.column_stack([gd * x[:, 1], np.zeros(len(x))])
    out = np.zeros(len(x))
    op.strain_rate_magnitude(x, u, np.zeros(len(x), np.uint8), nl.start, nl.nbr, re, c.n0, 2,
                             grid.box, grid.periodic, False, out)
    centre = np.all(np.abs(x - k * l0 / 2) < k * l0 / 2 - re - l0, axis=1)
    np.testing.assert_allclose(out[centre], gd / 2, rtol=1e-12)


@pytest.mark.parametrize("rho_b", [1000.0, 1990.0])  # one phase, and water hitting sediment
def test_collision_conserves_momentum_and_applies_restitution(rho_b):
    from wcmps.stepping import collisions

    x = np.array([[0.0, 0.0], [0.05, 0.0], [0.5, 0.5]])
    u = np.array([[1.0, 0.3], [-1.0, 0.0], [0.0, 0.0]])
    rho = np.array([1000.0, rho_b, 1000.0])
    kind = np.zeros(3, np.uint8)
    grid = make_grid([-0.5, -0.5], [1.0, 1.0], [False, False], 0.2)
    nl = NeighborList(grid, 0.2, 0.0)
    nl.build(x, kind)
    du = np.zeros_like(x)
    collisions(np.arange(3), x, u, rho, nl.start, nl.nbr, 2, grid.box, grid.periodic, 0.08, 0.2,
               du)
    v = u + du
    # momentum kept (masses ∝ ρ)
    np.testing.assert_allclose((rho[:, None] * v).sum(0), (rho[:, None] * u).sum(0), atol=1e-9)
    # normal relative velocity -2 becomes +0.4 (restitution 0.2); tangential part untouched
    assert (v[1, 0] - v[0, 0]) == pytest.approx(0.4)
    assert v[0, 1] == pytest.approx(0.3) and np.all(du[2] == 0)
    # the heavier particle's velocity changes less, in the ratio of the masses
    assert du[0, 0] / du[1, 0] == pytest.approx(-rho_b / 1000.0)
    # receding pairs are left alone
    du[:] = 0
    collisions(np.arange(3), x, -u, rho, nl.start, nl.nbr, 2, grid.box, grid.periodic, 0.08, 0.2,
               du)
    assert np.all(du == 0)
