"""The α-relaxed predictor–corrector step (method.md §6) and time-step control (§15).

Each step makes three gathers over the neighbour list, each writing only to particle i:
1. predictor at x^k: viscous term and (1−α)∇p^k (minimum-pressure form), u*, x*;
2. number density at x* and the EOS (free surface, clipping), then the boundary pressure;
3. corrector at x*: α∇p^{k+1}, u^{k+1}, and x^{k+1} = x^k + Δt u^{k+1}.
The minimum-pressure gradient needs no extra sweep: Σ p_j r W/r², Σ r W/r² and min p_j are
accumulated together and combined as Σ (p_j − p̂_i) r W/r² (method.md §5).

The option ``physics.pressure_gradient = "conservative"`` [C] replaces it by the force that
is the exact gradient of an energy of the number densities (a Hamiltonian MPS form):

    (1/ρ_i) ∇p_i ≈ (D/(ρ_i m1)) Σ (P_i + P_j) (−W'(r)/r) r_ij,   P = p (n0/n)²,

pairwise antisymmetric (momentum is conserved) and, without viscosity, energy conserving;
m1 = Σ −W'(r) r on the lattice makes it exact for a linear p there. It is accumulated in the
same tuple, with P_j for p_j, −W'/r for W/r² and −P_i for p̂_i.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .kernel import weight, weight_slope_over_r
from .neighbors import pair_vector
from .operators import harmonic_mean
from .particles import FLUID, WALL
from .physics.eos import particle_pressure

FAST = dict(parallel=True, fastmath=True, cache=True)


@njit(inline="always", cache=True)
def _min_pressure_add(acc, pj, gw, rx, ry, rz):
    """Add neighbour j to (Σ p_j r W/r², Σ r W/r², min p_j) held as a 7-tuple (§5)."""
    ax, ay, az, bx, by, bz, pmin = acc
    pg = pj * gw
    return (ax + pg * rx, ay + pg * ry, az + pg * rz, bx + gw * rx, by + gw * ry, bz + gw * rz,
            pj if pj < pmin else pmin)


@njit(inline="always", cache=True)
def _min_pressure_gradient(acc, scale):
    """scale · Σ (p_j − p̂_i) r W/r² = scale · (Σ p_j r W/r² − p̂_i Σ r W/r²)."""
    ax, ay, az, bx, by, bz, pmin = acc
    return scale * (ax - pmin * bx), scale * (ay - pmin * by), scale * (az - pmin * bz)


@njit(inline="always", cache=True)
def _conservative_closing(acc, pf_i):
    """Put −P_i in the p̂ slot: Σ P_j f r + P_i Σ f r is then Σ (P_i + P_j) f r."""
    ax, ay, az, bx, by, bz, _ = acc
    return (ax, ay, az, bx, by, bz, -pf_i)


@njit(inline="always", cache=True)
def _pressure_add(acc, conservative, p, pf, j, r, r2, re, rx, ry, rz):
    """Add neighbour j to the pressure-force tuple: P_j with −W'/r (conservative) or p_j
    with W/r² (minimum pressure, §5)."""
    if conservative:
        return _min_pressure_add(acc, pf[j], weight_slope_over_r(r, re), rx, ry, rz)
    return _min_pressure_add(acc, p[j], weight(r, re) / r2, rx, ry, rz)


@njit(inline="always", cache=True)
def _pressure_force(acc, scale, conservative, pf, i):
    """scale · ∇p from the tuple: Σ (P_i + P_j) f r, or Σ (p_j − p̂_i) W r/r² (pf unread)."""
    if conservative:
        acc = _conservative_closing(acc, pf[i])
    return _min_pressure_gradient(acc, scale)


@njit(parallel=True, cache=True)
def force_pressure(p, n, n0, out):
    """P_i = p_i (n0/n_i)² of the conservative pressure force (0 where n_i = 0)."""
    for i in prange(p.shape[0]):
        out[i] = p[i] * (n0 / n[i]) ** 2 if n[i] > 0.0 else 0.0


@njit(**FAST)
def predictor(x, u, p, rho, eta, kind, start, nbr, re, n0, lam, dim, box, periodic, g, dt,
              alpha, wall_visc, nu_art, xs, us, pf, conservative, m1):
    """u* = u + Δt [g + viscous − (1−α)∇p/ρ],  x* = x + Δt u*  (§6 step 3, §4.3).

    Wall and dummy neighbours add η_ij = wall_visc · η_i (2 for no slip, 0 for free slip).
    The artificial viscosity ρ_i ν_art acts between fluid particles only, so that it damps
    particle noise without adding wall friction. ``conservative`` selects the conservative
    pressure force with ``pf`` = P (module docstring); otherwise ``pf`` is unused.
    """
    n = x.shape[0]
    re2 = re * re
    cv = 2.0 * dim / (lam * n0)
    cg = dim / (m1 if conservative else n0)
    for i in prange(n):
        if kind[i] != FLUID:
            for d in range(dim):
                xs[i, d] = x[i, d]
                us[i, d] = u[i, d]
            continue
        vx = vy = vz = 0.0
        acc = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, p[i])
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            rx, ry, rz = pair_vector(x, i, j, dim, box, periodic)
            r2 = rx * rx + ry * ry + rz * rz
            if r2 >= re2 or r2 <= 0.0:
                continue
            r = math.sqrt(r2)
            w = weight(r, re)
            if kind[j] == FLUID:
                eij = harmonic_mean(eta[i], eta[j]) + rho[i] * nu_art
            else:
                eij = wall_visc * eta[i]
            c = eij * w
            vx += c * (u[j, 0] - u[i, 0])
            vy += c * (u[j, 1] - u[i, 1])
            if dim == 3:
                vz += c * (u[j, 2] - u[i, 2])
            acc = _pressure_add(acc, conservative, p, pf, j, r, r2, re, rx, ry, rz)
        inv = 1.0 / rho[i]
        gpx, gpy, gpz = _pressure_force(acc, (1.0 - alpha) * cg * inv, conservative, pf, i)
        ax = g[0] + cv * vx * inv - gpx
        ay = g[1] + cv * vy * inv - gpy
        us[i, 0] = u[i, 0] + dt * ax
        us[i, 1] = u[i, 1] + dt * ay
        xs[i, 0] = x[i, 0] + dt * us[i, 0]
        xs[i, 1] = x[i, 1] + dt * us[i, 1]
        if dim == 3:
            az = g[2] + cv * vz * inv - gpz
            us[i, 2] = u[i, 2] + dt * az
            xs[i, 2] = x[i, 2] + dt * us[i, 2]


@njit(**FAST)
def density_and_pressure(xs, rho0, kind, start, nbr, re, n0, n0_eos, beta, c0, p_min, p_max,
                         dim, box, periodic, n_const, n, p, wall_eos):
    """n* at x* for every particle; the EOS for fluid (and wall layers when ``wall_eos``).

    Boundary particles list fluid neighbours only; ``n_const`` adds their fixed
    boundary–boundary share so that their number density is complete.
    """
    m = xs.shape[0]
    re2 = re * re
    for i in prange(m):
        s = 0.0
        for k in range(start[i], start[i + 1]):
            rx, ry, rz = pair_vector(xs, i, nbr[k], dim, box, periodic)
            r2 = rx * rx + ry * ry + rz * rz
            if r2 < re2:
                s += weight(math.sqrt(r2), re)
        s += n_const[i]
        n[i] = s
        if kind[i] == FLUID or (wall_eos and kind[i] == WALL):
            p[i] = particle_pressure(s, n0, n0_eos, beta, rho0[i], c0, p_min, p_max)


@njit(**FAST)
def corrector(x, xs, us, u, p, rho, kind, start, nbr, re, n0, dim, box, periodic, dt, alpha,
              pf, conservative, m1):
    """u^{k+1} = u* − αΔt ∇p^{k+1}(x*)/ρ;  x^{k+1} = x^k + Δt u^{k+1}  (§6 steps 5–6)."""
    m = x.shape[0]
    re2 = re * re
    cg = dim / (m1 if conservative else n0)
    for i in prange(m):
        if kind[i] != FLUID:
            continue
        acc = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, p[i])
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            rx, ry, rz = pair_vector(xs, i, j, dim, box, periodic)
            r2 = rx * rx + ry * ry + rz * rz
            if r2 >= re2 or r2 <= 0.0:
                continue
            acc = _pressure_add(acc, conservative, p, pf, j, math.sqrt(r2), r2, re, rx, ry, rz)
        gpx, gpy, gpz = _pressure_force(acc, alpha * dt * cg / rho[i], conservative, pf, i)
        u[i, 0] = us[i, 0] - gpx
        u[i, 1] = us[i, 1] - gpy
        x[i, 0] += dt * u[i, 0]
        x[i, 1] += dt * u[i, 1]
        if dim == 3:
            u[i, 2] = us[i, 2] - gpz
            x[i, 2] += dt * u[i, 2]


@njit(parallel=True, cache=True)
def max_speed(u, kind):
    """max |u| over fluid particles; NaN if any velocity is NaN."""
    n = u.shape[0]
    s = np.zeros(n)
    for i in prange(n):
        if kind[i] == FLUID:
            v = 0.0
            for d in range(u.shape[1]):
                v += u[i, d] * u[i, d]
            s[i] = v
    return math.sqrt(s.max()) if n else 0.0


@njit(parallel=True, cache=True)
def apply_velocity_change(x, u, du, dt):
    """u += du, x += Δt du: the collisions' exchange, once every particle has gathered its
    own (no fastmath, so the rounding is that of the two array operations it replaces)."""
    for i in prange(x.shape[0]):
        for d in range(x.shape[1]):
            u[i, d] += du[i, d]
            x[i, d] += dt * du[i, d]


@njit(parallel=True, cache=True)
def copy_from(p, dst, src):
    for k in prange(dst.shape[0]):
        p[dst[k]] = p[src[k]]


def time_step(l0, c0, u_max, rho_min, eta_max, dim, cfl, visc_number, dt_max=None):
    """Δt = min(C_cfl l0/(c0 + U), C_visc ρ_min l0²/(2 D η_max)) (§15); returns (Δt, limit)."""
    dt_a = cfl * l0 / (c0 + u_max)
    dt_v = visc_number * rho_min * l0 * l0 / (2 * dim * eta_max) if eta_max > 0 else math.inf
    limits = {"acoustic": dt_a, "viscous": dt_v}
    if dt_max is not None:
        limits["dt_max"] = dt_max
    name = min(limits, key=limits.get)
    return limits[name], name


@njit(**FAST)
def collisions(x, u, rho, kind, start, nbr, dim, box, periodic, dist, restitution, du):
    """Collision model: fluid pairs closer than ``dist`` that approach exchange normal
    momentum with restitution e; each particle gathers its own share,
    Δu_i = (1 + e) m_j/(m_i + m_j) (u_n), with masses ρ V0, so the exchange is symmetric and
    momentum is conserved between phases of different density too."""
    m = x.shape[0]
    d2c = dist * dist
    e1 = 1.0 + restitution
    f = 0.5 * e1  # equal masses: the same rounding as the one-phase model always had
    for i in prange(m):
        for d in range(dim):
            du[i, d] = 0.0
        if kind[i] != FLUID:
            continue
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            if kind[j] != FLUID:
                continue
            rx, ry, rz = pair_vector(x, i, j, dim, box, periodic)
            r2 = rx * rx + ry * ry + rz * rz
            if r2 >= d2c or r2 <= 0.0:
                continue
            vn = (u[j, 0] - u[i, 0]) * rx + (u[j, 1] - u[i, 1]) * ry
            if dim == 3:
                vn += (u[j, 2] - u[i, 2]) * rz
            if vn >= 0.0:
                continue
            if rho[i] == rho[j]:
                c = f * vn / r2
            else:
                c = e1 * (rho[j] / (rho[i] + rho[j])) * vn / r2
            du[i, 0] += c * rx
            du[i, 1] += c * ry
            if dim == 3:
                du[i, 2] += c * rz
