"""Two-phase bookkeeping (method.md §3), smoothed and effective pressure (§8), the μ(I)
field (§9) and SPS (§11) on constructed particle sets with known answers."""

import math

import numpy as np
import pytest

from wcmps.case.loader import load_case
from wcmps.case.schema import Case
from wcmps.errors import CaseError
from wcmps.model import Model
from wcmps.particles import FLUID, SEDIMENT, WATER

from conftest import CASES

G, RHO_W, RHO_SAT = 9.81, 1000.0, 1990.0


def bed_case(**over) -> Case:
    return load_case(CASES / "static_bed.toml", [f"{k}={v}" for k, v in over.items()])


def hydrostatic_state(m: Model) -> None:
    """Exact hydrostatic pressure for the initial fill: water 0.2 m, bed top at 0.1 m."""
    P = m.particles
    z = P.x[:, 1]
    p = np.where(z > 0.1, RHO_W * G * (0.2 - z), RHO_W * G * 0.1 + RHO_SAT * G * (0.1 - z))
    P.p[:] = np.where(P.kind == FLUID, p, 0.0)
    P.u[:] = 0.0
    m.update_materials()


def test_volume_fraction_and_blended_density():
    m = Model(bed_case())
    P = m.particles
    f = P.kind == FLUID
    z = P.x[:, 1]
    re = m.re
    deep = f & (z < 0.1 - re)
    high = f & (z > 0.1 + re)
    np.testing.assert_allclose(P.conc[deep & (P.phase == SEDIMENT)], 1.0, rtol=1e-12)
    assert np.all(P.conc[high] == 0.0)
    # Across the flat interface the lattice is symmetric: the two layers next to it see
    # C and 1 − C (away from the side walls).
    mid = f & (np.abs(P.x[:, 0] - 0.15) < 0.05)
    below = mid & np.isclose(z, 0.1 - m.l0 / 2)
    above = mid & np.isclose(z, 0.1 + m.l0 / 2)
    assert P.conc[below].mean() == pytest.approx(1 - P.conc[above].mean(), abs=1e-12)
    assert P.conc[below].mean() > 0.5
    sed = f & (P.phase == SEDIMENT)
    assert np.all(P.rho[sed & (P.conc > 0.5)] == RHO_SAT)
    assert np.all(P.rho[f & (P.phase == WATER)] == RHO_W)


@pytest.mark.parametrize("mode", ["column_buoyant", "total_minus_hydrostatic", "total",
                                  "column_overburden", "column_mass"])
def test_effective_pressure_of_a_hydrostatic_bed(mode):
    m = Model(bed_case(**{"physics.effective_pressure": f"'{mode}'"}))
    hydrostatic_state(m)
    P = m.particles
    z = P.x[:, 1]
    # More than r_e away from the side walls, the floor and the interface p̃ is the exact
    # linear field.
    sel = ((P.kind == FLUID) & (P.phase == SEDIMENT) & (np.abs(P.x[:, 0] - 0.15) < 0.05)
           & (z < 0.1 - m.re) & (z > m.re))
    depth = 0.1 - z[sel]
    expected = {"column_buoyant": (RHO_SAT - RHO_W) * G * depth,
                "total_minus_hydrostatic": (RHO_SAT - RHO_W) * G * depth,
                "column_overburden": (RHO_SAT - RHO_W) * G * depth,
                "column_mass": (RHO_SAT - RHO_W) * G * depth,
                "total": RHO_W * G * 0.1 + RHO_SAT * G * depth}[mode]
    if mode != "column_buoyant":
        np.testing.assert_allclose(P.p_s[sel], expected, rtol=1e-9)
        return
    # The column method is exact in slope; its p_bed is p̃ of the top bed particle, which the
    # kernel smooths across the change of slope at the interface: a constant offset per
    # column, here under the buoyant weight of a quarter layer.
    offset = P.p_s[sel] - expected
    np.testing.assert_allclose(offset, offset.mean(), atol=1e-9)
    assert abs(offset.mean()) < 0.25 * (RHO_SAT - RHO_W) * G * m.l0


def test_column_bed_pressure_does_not_jump_when_top_particles_swap_rank():
    """Two top particles of a column at nearly the same height with different p̃: which
    one is a hair higher must not shift p_s of the whole column (§8.2)."""
    m = Model(bed_case())
    hydrostatic_state(m)
    P = m.particles
    z = P.x[:, 1]
    col = m.effective_pressure.columns(P.x)
    sed = (P.kind == FLUID) & (P.phase == SEDIMENT)
    c = col[np.argmin(np.abs(P.x[:, 0] - 0.15) + 10 * ~sed)]
    top = np.nonzero(sed & (col == c) & np.isclose(z, 0.1 - m.l0 / 2))[0]
    assert len(top) == 2
    below = sed & (col == c) & (z < 0.1 - 2 * m.l0)
    p_tilde = P.p_s.copy()
    results = []
    for k in (0, 1):
        P.x[top, 1] = 0.1 - m.l0 / 2
        P.x[top[k], 1] += 1e-9  # particle k is the highest
        P.p_s[:] = p_tilde
        P.p_s[top] += [40.0, -40.0]  # different p̃ (as at a side wall)
        m.effective_pressure.compute(P, m.fluid_rows, m.sediment_rows)
        results.append(P.p_s[below].copy())
    np.testing.assert_allclose(results[0], results[1], atol=1e-4)


def test_dry_bed_uses_total_pressure_and_grain_density():
    case = bed_case(fluid="[{min=[0.0,0.0],max=[0.3,0.1],phase='sediment'}]")
    m = Model(case)
    P = m.particles
    z = P.x[:, 1]
    P.p[:] = np.where(P.kind == FLUID, RHO_SAT * G * (0.1 - z), 0.0)
    P.u[:] = 0.0
    P.u[:, 0] = 0.01 * z  # simple shear: |E| = 0.005 in the interior
    m.update_materials()
    sel = (P.kind == FLUID) & (np.abs(P.x[:, 0] - 0.15) < 0.05) & (z < 0.1 - m.re) & (z > m.re)
    np.testing.assert_allclose(P.p_s[sel], RHO_SAT * G * (0.1 - z[sel]), rtol=1e-9)
    np.testing.assert_allclose(P.e_mag[sel], 0.005, rtol=1e-9)
    sd = case.materials.sediment
    expected_I = 2 * 0.005 * sd.diameter / np.sqrt(P.p_s[sel] / sd.grain_density)
    np.testing.assert_allclose(P.inertial[sel], expected_I, rtol=1e-9)


def _lone_grain(m: Model) -> int:
    """Turn the water particle at (0.1525, 0.1525) into sediment; its row after the rebuild
    that the model's per-phase row lists need."""
    P = m.particles
    k = int(np.nonzero((P.kind == FLUID) & np.isclose(P.x[:, 1], 0.1525)
                       & np.isclose(P.x[:, 0], 0.1525))[0][0])
    P.phase[k] = SEDIMENT
    pid = P.id[k]
    m.rebuild()
    return int(np.nonzero(P.id == pid)[0][0])


def test_dilute_sediment_has_floor_pressure_and_water_viscosity():
    m = Model(bed_case())
    P = m.particles
    # A lone sediment particle in the water: C = 0 (§3), p_s = floor (§8.4), friction scaled
    # to zero (§9.6), so its viscosity is the water's floor.
    k = _lone_grain(m)
    hydrostatic_state(m)
    assert P.conc[k] == 0.0
    assert P.p_s[k] == m.case.physics.p_s_floor
    assert P.eta[k] == pytest.approx(1e-3)
    assert P.rho[k] == RHO_W
    # Without the weakening it keeps its (floor-pressure) friction.
    m2 = Model(bed_case(**{"materials.sediment.dilute_weakening": "false"}))
    k = _lone_grain(m2)
    hydrostatic_state(m2)
    assert m2.particles.eta[k] > 1e-2


def test_deviatoric_strain_rate_removes_isotropic_expansion():
    for option, expected in (("'full'", math.sqrt(0.5 * 2 * 0.01**2)), ("'deviatoric'", 0.0)):
        m = Model(bed_case(**{"physics.strain_rate": option}))
        P = m.particles
        P.u[:] = 0.01 * P.x * (P.kind == FLUID)[:, None]  # ∇·u = 0.02, no shear
        m.update_materials(for_output=True)
        z = P.x[:, 1]
        sel = (P.kind == FLUID) & (np.abs(P.x[:, 0] - 0.15) < 0.05) & (z > m.re) & (z < 0.2 - m.re)
        np.testing.assert_allclose(P.e_mag[sel], expected, atol=1e-12)


def test_sps_adds_smagorinsky_viscosity_to_water():
    m = Model(bed_case(**{"turbulence.model": "'sps'"}))
    P = m.particles
    P.u[:] = 0.0
    P.u[:, 0] = 0.5 * P.x[:, 1] * (P.kind == FLUID)
    m.update_materials()
    z = P.x[:, 1]
    sel = ((P.kind == FLUID) & (P.phase == WATER) & (np.abs(P.x[:, 0] - 0.15) < 0.05)
           & (z > 0.1 + m.re) & (z < 0.2 - m.re))
    nu_t = (0.18 * m.l0) ** 2 * 2 * 0.25  # |E| = γ̇/2 = 0.25
    np.testing.assert_allclose(P.eta[sel], 1e-3 + RHO_W * nu_t, rtol=1e-9)


def test_later_fill_cuts_earlier_one_and_sediment_needs_material(tmp_path):
    m = Model(bed_case())
    P = m.particles
    f = P.kind == FLUID
    assert len(np.unique(np.round(P.x[f], 9), axis=0)) == f.sum()  # no doubled particles
    assert np.all(P.phase[f & (P.x[:, 1] < 0.1)] == SEDIMENT)
    assert np.all(P.phase[f & (P.x[:, 1] > 0.1)] == WATER)
    text = (CASES / "static_bed.toml").read_text()
    start = text.index("[materials.sediment]")
    bad = tmp_path / "bad.toml"
    bad.write_text(text[:start] + text[text.index("[physics]"):])
    with pytest.raises(CaseError, match="materials.sediment is required"):
        load_case(bad)


def test_the_effective_pressure_follows_the_gravity_acting_now():
    """While physics.gravity_ramp loads the fill the grains carry the weight of the gravity
    applied so far: the geostatic p_s (column_overburden, ρ_sat g d in a dry column) at half
    the gravity is half the full one (above the 1 Pa floor)."""
    m = Model(load_case(CASES / "granular_collapse.toml", ["physics.gravity_ramp=0.1"]))
    P = m.particles
    m.g[:] = m.g_full
    m.update_materials()
    full = P.p_s.copy()
    m.g[:] = 0.5 * m.g_full
    m.update_materials()
    deep = full > 100.0
    assert deep.sum() > 100
    np.testing.assert_allclose(P.p_s[deep], 0.5 * full[deep], rtol=1e-12)


def test_geostatic_pressure_is_the_weight_above_even_when_the_top_row_sinks():
    """column_mass in a dry column (ρ_sat g d): on the lattice d is the depth below the
    fill's top, in every column, the last one holding one particle per row (a fill 19 l0
    wide in columns of 2 l0) too; when the top row sinks l0/4 into the one below (as the
    free-surface rule lets it), the grains below still carry its whole weight."""
    fill = "fluid=[{min=[0.0,0.0],max=[0.095,0.1],phase='sediment'}]"
    m = Model(load_case(CASES / "granular_collapse.toml",
                        [fill, "physics.effective_pressure='column_mass'"]))
    P = m.particles
    sed = (P.kind == FLUID) & (P.phase == SEDIMENT)
    rho_bulk = m.case.materials.sediment.saturated_density(m.case.materials.water.density)
    z = P.x[:, 1]
    m.update_materials()
    np.testing.assert_allclose(P.p_s[sed], rho_bulk * G * (0.1 - z[sed]), rtol=1e-12)
    top = sed & np.isclose(z, 0.1 - 0.5 * m.l0)
    below = sed & (z < 0.1 - 2 * m.l0)
    want = P.p_s[below].copy()
    P.x[top, 1] -= 0.25 * m.l0
    m.update_materials()
    np.testing.assert_allclose(P.p_s[below], want, rtol=1e-12)
