"""Rheology limits (method.md §9)."""

import math

import pytest

from wcmps.physics.rheology import (SERIES_SWITCH, dilute_scale, herschel_bulkley_viscosity,
                                    inertial_number, mu_i_viscosity, mu_of_I,
                                    regularized_yield_viscosity)

PAR = dict(d_s=3.5e-3, mu1=0.60, mu2=0.70, i0=0.75, m=300.0, rho_i=1000 * 0.47, k_gamma=2.0)


def eta0(p_s, d_s, mu1, mu2, i0, m, rho_i, k_gamma):
    """η_0 of method.md §9.4 (k_gamma = 2 gives its printed form)."""
    return mu1 * p_s * m / 2 + (mu2 - mu1) * 0.5 * k_gamma * d_s * math.sqrt(rho_i * p_s) / i0


def test_mu_i_limits():
    assert mu_of_I(0.0, 0.6, 0.7, 0.75) == 0.6
    assert mu_of_I(1e12, 0.6, 0.7, 0.75) == pytest.approx(0.7, abs=1e-9)
    assert mu_of_I(0.75, 0.6, 0.7, 0.75) == pytest.approx(0.65)


def test_zero_strain_rate_is_finite_and_equals_eta0():
    p_s = 500.0
    v = mu_i_viscosity(0.0, p_s, eta_max=1e12, **PAR)
    assert math.isfinite(v)
    assert v == pytest.approx(eta0(p_s, **PAR), rel=1e-12)
    assert mu_i_viscosity(1e-12, p_s, eta_max=1e12, **PAR) == pytest.approx(v, rel=1e-9)


def test_continuity_across_series_switch():
    e = SERIES_SWITCH / 300.0
    below = regularized_yield_viscosity(2.0, e * (1 - 1e-9), 300.0)
    above = regularized_yield_viscosity(2.0, e * (1 + 1e-9), 300.0)
    assert below == pytest.approx(above, rel=1e-10)
    for eps in (1e-3, 1e-6):
        a = mu_i_viscosity(e * (1 - eps), 500.0, eta_max=1e12, **PAR)
        b = mu_i_viscosity(e * (1 + eps), 500.0, eta_max=1e12, **PAR)
        assert a == pytest.approx(b, rel=10 * eps)


def test_large_strain_rate_gives_mu2_stress():
    """|E| → ∞: stress 2 η |E| → μ2 p_s (I → ∞), and I scales as documented."""
    p_s, e = 500.0, 1e7
    eta = mu_i_viscosity(e, p_s, eta_max=1e30, **PAR)
    assert 2 * eta * e == pytest.approx(0.70 * p_s, rel=1e-3)
    assert inertial_number(e, p_s, PAR["d_s"], PAR["rho_i"], 2.0) == pytest.approx(
        2 * e * PAR["d_s"] / math.sqrt(p_s / PAR["rho_i"]))


def test_cap():
    assert mu_i_viscosity(0.0, 1e5, eta_max=50.0, **PAR) == 50.0
    assert herschel_bulkley_viscosity(0.0, 10.0, 1.0, 1.0, 1000.0, 2.0, 7.0) == 7.0


def test_bingham_and_herschel_bulkley():
    # Far above yield: stress → τ_y + μ_p γ̇
    e = 50.0
    eta = herschel_bulkley_viscosity(e, 0.2, 1.0, 1.0, 1e4, 2.0, 1e9)
    assert 2 * eta * e == pytest.approx(0.2 + 1.0 * 100.0, rel=1e-9)
    # Power law: K γ̇^(n−1)
    eta = herschel_bulkley_viscosity(e, 0.0, 3.0, 0.5, 1e4, 2.0, 1e9)
    assert eta == pytest.approx(3.0 * 100.0 ** -0.5)


def test_dilute_weakening():
    assert dilute_scale(0.6, 0.2) == 0.0
    assert dilute_scale(0.6, 1.0) == 0.6
    assert dilute_scale(0.6, 0.625) == pytest.approx(math.tan(math.atan(0.6) * 0.5))


def test_the_bagnold_profile_carries_the_weight_of_the_layer_above():
    """The exact incline solution of `wcmps validate granular_incline` against the code's μ(I)
    viscosity (§9.2–9.4, dry): with γ̇ = du/dy of the profile (|E| = γ̇/2) and p_s = ρ_bulk
    g cosθ (h − y), the stress η γ̇ is the weight's shear component ρ_bulk g sinθ (h − y)."""
    import numpy as np

    from conftest import CASES
    from wcmps.case.loader import load_case
    from wcmps.physics.rheology import mu_i_viscosity
    from wcmps.validation.incline import RUNS, bagnold

    sed = load_case(CASES / "granular_incline.toml").materials.sediment
    rho_bulk = sed.packing * sed.grain_density
    for deg, h in RUNS:
        th = math.radians(deg)
        y = np.linspace(0.0, 0.95 * h, 60)
        dy = 1e-7
        gd = (bagnold(y + dy, h, th, sed) - bagnold(y - dy, h, th, sed)) / (2 * dy)
        p_s = rho_bulk * 9.81 * math.cos(th) * (h - y)
        tau = np.array([2 * mu_i_viscosity(0.5 * g, p, sed.diameter, sed.mu1, sed.mu2, sed.i0,
                                           sed.regularization_m, sed.grain_density,
                                           sed.k_gamma, 1e12) * 0.5 * g
                        for g, p in zip(gd, p_s)])
        np.testing.assert_allclose(tau, rho_bulk * 9.81 * math.sin(th) * (h - y), rtol=1e-6)


def test_the_incline_judge_passes_the_exact_profile_and_fails_a_slow_one():
    import numpy as np

    from conftest import CASES
    from wcmps.case.loader import load_case
    from wcmps.validation.incline import ProfileMonitor, bagnold, judge

    sed = load_case(CASES / "granular_incline.toml").materials.sediment
    th, h, l0 = math.radians(23.0), 0.04, 0.002
    yc = (np.arange(20) + 0.5) * l0
    # 20 particles a row; with ``empty`` the top row's have settled into the row below
    for factor, empty, ok in ((1.0, False, True), (1.0, True, True), (0.85, False, False)):
        mon = ProfileMonitor(h)
        count = np.full(20, 20)
        if empty:
            count[-1] = 0
        for k in range(50):
            mon.sums.append(count * factor * bagnold(yc, h, th, sed))
            mon.counts.append(count)
            mon.surface.append(factor * float(bagnold(h - 0.5 * l0, h, th, sed)))
            mon.energy.append(1.0 - (1 - factor) * k / 49)
        r = judge(mon, th, sed, l0)
        assert all(v["pass"] == ok for v in r.values() if "pass" in v), r
        assert r["profile_l2_rel"]["rows_left_empty"] == int(empty)
