"""Rheology (method.md §9): strain-rate magnitude |E|, effective pressure p_s and density →
effective viscosity. Each formula is a plain function compiled with numba so that the CPU
loops (and a GPU backend later) call the same source.

Conventions: |E| = sqrt(½ E:E) (§7); the shear rate γ̇ = k_gamma |E| with k_gamma = 2 by
default (simple shear u = γ̇ y gives |E| = γ̇/2). A yield stress τ_y enters through the
Papanastasiou-regularized term τ_y [1 − exp(−m|E|)] / (2|E|) (§9.4), evaluated with its
series for m|E| < 1e-6 so that |E| → 0 gives the finite limit τ_y m / 2.
"""

from __future__ import annotations

import math

from numba import njit, prange

SERIES_SWITCH = 1e-6


@njit(inline="always", cache=True)
def regularized_yield_viscosity(tau_y, e_mag, m):
    """τ_y [1 − exp(−m|E|)] / (2|E|), finite as |E| → 0 (Papanastasiou 1987, §9.4)."""
    x = m * e_mag
    if x < SERIES_SWITCH:
        # (1 − e^{−x})/x = 1 − x/2 + x²/6 − ...
        return 0.5 * tau_y * m * (1.0 - 0.5 * x + x * x / 6.0)
    return tau_y * (1.0 - math.exp(-x)) / (2.0 * e_mag)


@njit(inline="always", cache=True)
def mu_of_I(inertial, mu1, mu2, i0):
    """μ(I) = μ1 + (μ2 − μ1) I / (I0 + I) (Jop et al. 2006, §9.1)."""
    return mu1 + (mu2 - mu1) * inertial / (i0 + inertial)


@njit(inline="always", cache=True)
def inertial_number(e_mag, p_s, d_s, rho_i, k_gamma):
    """I = γ̇ d_s / sqrt(p_s / ρ_I), ρ_I = ρ_w C_d immersed or ρ_grain dry (§9.2)."""
    return k_gamma * e_mag * d_s / math.sqrt(p_s / rho_i)


@njit(inline="always", cache=True)
def dilute_scale(mu, conc):
    """Friction angle scaled by (C − 0.25)/0.75 for C > 0.25, zero below (§9.6)."""
    s = (conc - 0.25) / 0.75
    if s <= 0.0:
        return 0.0
    if s >= 1.0:
        return mu
    return math.tan(math.atan(mu) * s)


@njit(inline="always", cache=True)
def mu_i_viscosity(e_mag, p_s, d_s, mu1, mu2, i0, m, rho_i, k_gamma, eta_max):
    """Regularized μ(I) viscosity, capped at η_max (§9.3–9.5).

    η = μ1 p_s [1 − exp(−m|E|)]/(2|E|) + (μ2 − μ1) p_s I / (2|E| (I0 + I)); the second term
    is written as (μ2 − μ1)(k_gamma/2) d_s sqrt(ρ_I p_s) / (I0 + I), which stays finite.
    """
    inertial = inertial_number(e_mag, p_s, d_s, rho_i, k_gamma)
    eta = regularized_yield_viscosity(mu1 * p_s, e_mag, m)
    eta += (mu2 - mu1) * 0.5 * k_gamma * d_s * math.sqrt(rho_i * p_s) / (i0 + inertial)
    return eta if eta < eta_max else eta_max


@njit(inline="always", cache=True)
def herschel_bulkley_viscosity(e_mag, tau_y, consistency, n_index, m, k_gamma, eta_max):
    """τ_y-regularized Herschel–Bulkley: K γ̇^(n−1) + τ_y [1 − exp(−m|E|)]/(2|E|), capped.

    n_index = 1 is Bingham with plastic viscosity K. γ̇^(n−1) is capped at η_max for n < 1
    as γ̇ → 0.
    """
    gd = k_gamma * e_mag
    if n_index == 1.0:
        plastic = consistency
    elif gd <= 0.0:
        plastic = eta_max if n_index < 1.0 else 0.0
    else:
        plastic = consistency * gd ** (n_index - 1.0)
    eta = plastic + regularized_yield_viscosity(tau_y, e_mag, m)
    return eta if eta < eta_max else eta_max


@njit(parallel=True, cache=True)
def herschel_bulkley_field(e_mag, kind, phase, which, tau_y, consistency, n_index, m, k_gamma,
                           eta_max, eta):
    for i in prange(e_mag.shape[0]):
        if kind[i] == 0 and phase[i] == which:
            eta[i] = herschel_bulkley_viscosity(e_mag[i], tau_y, consistency, n_index, m, k_gamma,
                                                eta_max)


@njit(parallel=True, cache=True)
def mu_i_field(rows, e_mag, p_s, conc, wet, d_s, mu1, mu2, i0, m, rho_wet, rho_dry,
               k_gamma, eta_max, dilute, eta_min, inertial, eta):
    """η_i and I_i of the sediment particles ``rows`` (§9.2–9.6); ρ_I = ρ_w C_d where the
    column holds water, ρ_grain where it is dry. [C] η_i ≥ eta_min (the water viscosity), so
    that dilute grains, whose friction §9.6 removes, still feel the fluid's viscosity."""
    for k in prange(rows.shape[0]):
        i = rows[k]
        a1, a2 = mu1, mu2
        if dilute:
            a1 = dilute_scale(mu1, conc[i])
            a2 = dilute_scale(mu2, conc[i])
        rho_i = rho_wet if wet[i] else rho_dry
        inertial[i] = inertial_number(e_mag[i], p_s[i], d_s, rho_i, k_gamma)
        eta[i] = max(eta_min, mu_i_viscosity(e_mag[i], p_s[i], d_s, a1, a2, i0, m, rho_i,
                                             k_gamma, eta_max))


class HerschelBulkley:
    """Bingham (n = 1, K = plastic viscosity) and Herschel–Bulkley, Papanastasiou-regularized."""

    needs_strain_rate = True

    def __init__(self, material):
        self.tau_y = material.yield_stress
        self.k = material.viscosity if material.consistency is None else material.consistency
        self.n = 1.0 if material.rheology == "bingham" else material.flow_index
        self.m = material.regularization_m
        self.k_gamma = material.k_gamma
        self.eta_max = material.eta_max

    def effective_viscosity(self, e_mag, kind, phase, out):
        herschel_bulkley_field(e_mag, kind, phase, 0, self.tau_y, self.k, self.n, self.m,
                               self.k_gamma, self.eta_max, out)
        return out


class MuI:
    """Regularized μ(I) of the sediment phase (§9.1–9.6), immersed or dry (§9.2)."""

    def __init__(self, sediment, water_density: float, water_viscosity: float):
        self.s = sediment
        self.eta_min = water_viscosity
        self.rho_wet = water_density * sediment.drag_coefficient
        self.rho_dry = sediment.grain_density

    def effective_viscosity(self, P, wet, rows) -> None:
        s = self.s
        mu_i_field(rows, P.e_mag, P.p_s, P.conc, wet, s.diameter, s.mu1, s.mu2, s.i0,
                   s.regularization_m, self.rho_wet, self.rho_dry, s.k_gamma, s.eta_max,
                   s.dilute_weakening, self.eta_min, P.inertial, P.eta)


def make_rheology(material):
    if material.rheology == "newtonian":
        return Newtonian(material.viscosity)
    return HerschelBulkley(material)


class Newtonian:
    """Constant viscosity η."""

    def __init__(self, viscosity: float):
        self.viscosity = float(viscosity)

    needs_strain_rate = False

    def effective_viscosity(self, e_mag, kind, phase, out):
        out[(kind == 0) & (phase == 0)] = self.viscosity
        return out
