"""The pressure force of the predictor (method.md §5, §6): the minimum-pressure gradient and
the conservative option. Driven through ``stepping.predictor`` with u = 0, η = 0, g = 0 and
α = 0, so that u* = −Δt ∇p/ρ."""

import numpy as np
import pytest

from wcmps import stepping
from wcmps.boundaries.wall_velocity import NO_FRAMES
from wcmps.kernel import lattice_constants, weight_np
from wcmps.neighbors import NeighborList, make_grid
from conftest import no_diffusion

L0 = 0.1


def _cloud(dim, k, jitter, seed=0):
    ax = (np.arange(k) + 0.5) * L0
    g = np.meshgrid(*([ax] * dim), indexing="ij")
    x = np.stack([a.ravel() for a in g], 1)
    rng = np.random.default_rng(seed)
    return x + jitter * L0 * rng.uniform(-1, 1, x.shape)


def _acceleration(x, p, nd, rho, re, conservative, dt=1e-3, skin=0.0):
    """−∇p/ρ as the predictor applies it (all particles fluid, no walls); with a ``skin`` the
    list holds pairs beyond r_e as well, which must add nothing."""
    n, dim = x.shape
    c = lattice_constants(L0, re, dim)
    k = x.max() + L0
    grid = make_grid([-L0] * dim, [k + L0] * dim, [False] * dim, re + skin)
    nl = NeighborList(grid, re, skin)
    nl.build(x, np.zeros(n, np.uint8))
    xs, us = x.copy(), np.zeros_like(x)
    pk = np.zeros(n, np.int64)
    stepping.pressure_keys(p, nd, c.n0, conservative, pk)
    stepping.predictor(np.arange(n), x, np.zeros_like(x), pk, rho, np.zeros(n), np.zeros(n, np.uint8), nl.start,
                       nl.nbr, re, c.n0, c.lam, dim, grid.box, grid.periodic, np.zeros(3), dt,
                       0.0, 0.0, NO_FRAMES, 0.0, xs, us, conservative, c.m1, *no_diffusion(n))
    return us / dt, c


def _number_density(x, re):
    d = np.sqrt(((x[None, :, :] - x[:, None, :]) ** 2).sum(-1))
    np.fill_diagonal(d, np.inf)
    return weight_np(d, re).sum(1)


@pytest.mark.parametrize("dim,re_over", [(2, 4.0), (2, 2.1), (3, 3.2)])
def test_conservative_force_exact_for_linear_pressure_on_lattice(dim, re_over):
    k = 14 if dim == 2 else 10
    x = _cloud(dim, k, 0.0)
    re = re_over * L0
    grad = np.array([3.0, -2.0, 1.5])[:dim]
    p = 50.0 + x @ grad
    c = lattice_constants(L0, re, dim)
    a, _ = _acceleration(x, p, np.full(len(x), c.n0), np.full(len(x), 2.0), re, True)
    centre = np.all(np.abs(x - k * L0 / 2) < k * L0 / 2 - re - L0, axis=1)
    assert centre.sum() > 4
    np.testing.assert_allclose(a[centre], np.broadcast_to(-grad / 2.0, a[centre].shape),
                               rtol=1e-10, atol=1e-10)


def test_conservative_force_conserves_momentum_and_minimum_pressure_does_not():
    x = _cloud(2, 12, 0.3, seed=1)
    n = len(x)
    rng = np.random.default_rng(2)
    re = 4.0 * L0
    p = rng.uniform(0.0, 100.0, n)
    nd = _number_density(x, re)
    rho = np.where(rng.uniform(size=n) < 0.5, 1000.0, 1990.0)  # two phases
    a, _ = _acceleration(x, p, nd, rho, re, True)
    force = (rho[:, None] * a).sum(0)
    scale = np.abs(rho[:, None] * a).sum(0)
    assert np.all(np.abs(force) < 1e-12 * scale)
    a_min, _ = _acceleration(x, p, nd, rho, re, False)
    assert np.abs((rho[:, None] * a_min).sum(0)).max() > 1e-3 * np.abs(rho[:, None] * a_min).sum()


def test_conservative_force_is_the_gradient_of_an_energy_of_the_number_densities():
    """With p(n) = K (n/n0)³, P = p (n0/n)² = K n/n0, and the force on i is −∂E/∂x_i of
    E = V0 (D/m1) Σ_k K n_k²/(2 n0); checked by central differences on a disordered cloud."""
    x = _cloud(2, 8, 0.25, seed=3)
    n, dim = x.shape
    re = 3.1 * L0
    c = lattice_constants(L0, re, dim)
    K = 7.0

    def energy(y):
        nd = _number_density(y, re)
        return dim / c.m1 * (K * nd**2 / (2.0 * c.n0)).sum()

    nd = _number_density(x, re)
    rho = np.full(n, 1.0)  # m_i/V0 = ρ_i: the force per V0 is ρ_i a_i
    a, _ = _acceleration(x, K * (nd / c.n0) ** 3, nd, rho, re, True)
    h = 1e-6 * L0
    for i in (0, n // 2 + 3, n - 5):
        for d in range(dim):
            xp, xm = x.copy(), x.copy()
            xp[i, d] += h
            xm[i, d] -= h
            dE = (energy(xp) - energy(xm)) / (2 * h)
            assert a[i, d] == pytest.approx(-dE, rel=1e-6, abs=1e-9 * np.abs(a).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_minimum_pressure_gradient_equals_its_formula(dim):
    """(D/n0) Σ (p_j − p̂_i) r W/r², p̂_i = min(p_i, min_j p_j) over the neighbours within r_e
    (method.md §5), on a disordered cloud with negative pressures too: the sweep takes the
    minimum over integer keys of p, which must order like the pressures, and over the pairs
    within r_e only, though the list (with a skin) holds more."""
    x = _cloud(dim, 9 if dim == 2 else 6, 0.3, seed=3)
    n = len(x)
    re = (4.0 if dim == 2 else 3.2) * L0
    p = np.random.default_rng(4).uniform(-50.0, 100.0, n)
    rho = np.full(n, 1000.0)
    a, c = _acceleration(x, p, _number_density(x, re), rho, re, False, skin=1.5 * L0)
    r = x[None, :, :] - x[:, None, :]  # r_ij = x_j − x_i
    d = np.sqrt((r**2).sum(-1))
    np.fill_diagonal(d, np.inf)
    near = d < re
    p_hat = np.minimum(p, np.where(near, p[None, :], np.inf).min(1))
    f = np.where(near, weight_np(d, re) / d**2, 0.0)
    want = -(dim / c.n0) * ((p[None, :] - p_hat[:, None])[..., None] * f[..., None] * r).sum(1)
    np.testing.assert_allclose(a, want / rho[:, None], rtol=1e-9, atol=1e-9 * np.abs(want).max() / 1000)


def test_pressure_energy_is_the_potential_of_the_conservative_pressure():
    """Φ' = P = p n0²/n² (the P of the conservative force), Φ = 0 where p = 0."""
    from wcmps.physics.eos import pressure_energy, tait_pressure

    n0, n0_eos, rho0, c0 = 4.2, 4.2 * 0.99, 1000.0, 20.0
    n = np.linspace(0.9, 1.1, 40) * n0  # not on the kink at n0_eos
    h = 1e-7 * n0
    slope = (pressure_energy(n + h, n0, n0_eos, rho0, c0)
             - pressure_energy(n - h, n0, n0_eos, rho0, c0)) / (2 * h)
    p = np.maximum(0.0, tait_pressure(n, n0_eos, rho0, c0))
    np.testing.assert_allclose(slope, p * n0**2 / n**2, rtol=1e-5, atol=1e-3)
    assert (pressure_energy(n[n < n0_eos], n0, n0_eos, rho0, c0) == 0).all()


def _still_water_energy(options):
    """Kinetic + gravity + pressure energy (``Model.mechanical_energy``) every 10 steps of a
    tank of water released from its lattice, without artificial viscosity or collisions."""
    from conftest import CASES
    from wcmps.case.loader import load_case
    from wcmps.model import Model

    case = load_case(CASES / "hydrostatic.toml", ["particles.l0=0.02",
                     "physics.artificial_viscosity=0.0", "numerics.collision_distance=0.0",
                     *options])
    m = Model(case)
    energy = []
    while m.time < 0.5:
        for _ in range(10):
            m.step()
        energy.append(sum(m.mechanical_energy().values()))
    return np.array(energy)


def _falls(e):
    """Energy lost over the run, and its largest rise above an earlier low: with gravity
    constant and only viscosity dissipating, a conserving scheme can lose energy but gain
    only its time integration's ripple, a fraction of what it loses."""
    lost = e[0] - e[-1]
    rise = max(e[k] - e[: k + 1].min() for k in range(len(e)))
    return lost > 0.1 and rise < 0.3 * lost, (lost, rise)


def test_still_water_energy_falls_with_conservative_force_and_wall_eos():
    """The conservative force with the walls' own EOS pressure is the gradient of the
    pressure energy that ``mechanical_energy`` counts: the total only falls."""
    ok, info = _falls(_still_water_energy(["physics.pressure_gradient='conservative'",
                                          "physics.wall_pressure='eos_copy'"]))
    assert ok, info  # lost 0.26 J, rose at most 0.057 J


def test_still_water_keeps_its_energy_with_the_enhanced_scheme_and_wall_eos():
    """The enhanced scheme starts the fill and the wall layer it loads in hydrostatic
    equilibrium (the walls' offsets, physics/diffusion.py): the total may only fall, and it
    rises nowhere by more than 1e-4 of the fill's potential energy above the floor,
    ρ g H² L/2 (measured: falls 0.0044 J/m, largest rise 0.0010 J/m of 78.5 J/m; the walls
    starting at p = 0 fell 0.12 and rose 0.037 J/m, extrapolated walls gain 0.23 J/m)."""
    e = _still_water_energy(["physics.scheme='enhanced'", "physics.wall_pressure='eos_copy'"])
    scale = 1000.0 * 9.81 * 0.2**2 * 0.4 / 2
    rise = max(e[k] - e[: k + 1].min() for k in range(len(e)))
    assert e[-1] <= e[0] and rise < 1e-4 * scale, (e[0] - e[-1], rise)


@pytest.mark.xfail(strict=True, reason="a defect of the defaults (minimum-pressure gradient, "
                   "extrapolated wall pressure), not a desired behaviour: they are not the "
                   "gradient of an energy and feed still water about 7 J/m in 0.5 s "
                   "(docs/validation.md); a fix makes this pass, and the strict xfail fail")
def test_still_water_energy_falls_with_the_default_pressure_force():
    ok, info = _falls(_still_water_energy([]))
    assert ok, info
