"""The seawall scour case (cases.md S2): the hole's measures on a known profile, and
`wcmps validate seawall_scour --quick` as a smoke test of the whole chain (inflow over the
crest, outflow, two phases, the scour series, profiles and snapshots)."""

import json
import math

import numpy as np
import pytest

from conftest import run_cli
from wcmps.analysis.scour import COLUMNS, hole
from wcmps.analysis.transport import sediment_flux
from wcmps.particles import FLUID, SEDIMENT, WALL, WATER


def test_the_hole_of_a_known_profile():
    x = np.linspace(0.0, 1.8, 181)
    z = np.zeros_like(x)
    dig = (x > 0.1) & (x < 0.5)
    z[dig] = -0.12 * np.sin(np.pi * (x[dig] - 0.1) / 0.4)        # deepest at 0.3 m
    mound = (x > 0.5) & (x < 0.9)
    z[mound] = 0.03 * np.sin(np.pi * (x[mound] - 0.5) / 0.4)     # ridge at 0.7 m
    h = hole(x, z, 0.0, (0.0, 1.8), 0.005)
    assert h["scour_depth"] == pytest.approx(0.12, abs=1e-4)
    assert h["x_deepest"] == pytest.approx(0.3, abs=0.01)
    # below z0 − 5 mm: where 0.12 sin(π s/0.4) > 0.005
    s = 0.4 / np.pi * np.arcsin(0.005 / 0.12)
    assert h["hole_length"] == pytest.approx(0.4 - 2 * s, abs=0.02)
    assert h["ridge_height"] == pytest.approx(0.03, abs=1e-4)
    assert h["x_ridge"] == pytest.approx(0.7, abs=0.01)
    # the stream lowers the whole bed by 1 cm: the hole is measured from that level
    low = hole(x, z - 0.01 * (x > 0.4), 0.0, (0.0, 1.8), 0.005)
    assert low["hole_length"] == pytest.approx(h["hole_length"], abs=0.03)
    assert low["scour_depth"] == pytest.approx(0.12, abs=1e-4)
    assert h["local_depth"] == pytest.approx(0.12, abs=1e-4)
    assert low["local_depth"] == pytest.approx(0.11, abs=1e-4)
    flat = hole(x, np.zeros_like(x), 0.0, (0.0, 1.8), 0.005)
    assert flat["scour_depth"] == 0.0 and flat["hole_length"] == 0.0
    assert flat["ridge_height"] == 0.0 and math.isnan(flat["x_ridge"])


def test_the_sediment_flux_splits_suspended_particles_from_the_bed():
    """A bed of 100 particles (C = 1) creeping back at 1 mm/s, 4 suspended ones (C = 0.1)
    at 0.5 m/s sinking at 1 cm/s among water sinking at 0.2 cm/s, a wall particle and a
    grain outside the reach: the fluxes Σ u_x V / L of each, exactly."""
    n_bed, n_susp = 100, 4
    x = np.zeros((n_bed + n_susp + 3 + 2, 2))
    x[:, 0] = 0.5
    x[n_bed: n_bed + n_susp, 1] = [0.02, 0.03, 0.04, 0.05]
    x[n_bed + n_susp: n_bed + n_susp + 3, 1] = [0.025, 0.035, 0.2]   # water, the last above
    x[-1, 0] = 2.0                                                     # sediment out of reach
    u = np.zeros_like(x)
    u[:n_bed, 0] = -1e-3
    u[n_bed: n_bed + n_susp] = [0.5, -0.01]
    u[n_bed + n_susp: n_bed + n_susp + 3, 1] = [-0.002, -0.002, 0.3]
    u[-2:, 0] = 7.0                                                    # a wall; a far grain
    kind = np.full(len(x), FLUID)
    kind[-2] = WALL
    phase = np.full(len(x), SEDIMENT)
    phase[n_bed + n_susp: n_bed + n_susp + 3] = WATER
    conc = np.ones(len(x))
    conc[n_bed: n_bed + n_susp + 3] = 0.1
    f = sediment_flux(x, u, kind, phase, conc, 1e-4, (0.0, 1.0))
    assert f["bed_flux_m2_s"] == pytest.approx(-100 * 1e-3 * 1e-4)
    assert f["suspended_flux_m2_s"] == pytest.approx(4 * 0.5 * 1e-4)
    assert f["suspended_count"] == 4
    assert f["suspended_vertical_velocity_m_s"] == pytest.approx(-0.01)
    assert f["water_vertical_velocity_m_s"] == pytest.approx(-0.002)   # not the one above


def test_validate_seawall_scour_quick_runs_the_whole_chain(tmp_path):
    out = tmp_path / "s2"
    code = run_cli("validate", "seawall_scour", "--quick", "-o", out, "-q")
    result = json.loads((out / "metrics.json").read_text())
    assert code == (0 if result["pass"] else 1)
    m = result["metrics"]
    # what must hold in any run, however short
    for key in ("reached_end_s", "sediment_balance_exact", "accounting_rows_broken",
                "particles_lost", "hole_off_the_floor_m", "ridge_inside_the_sand_m"):
        assert m[key]["pass"], (key, m[key])
    sed = m["sediment"]
    assert sed["present"] + sed["left"] + sed["removed"] == sed["initial"] > 0
    # the jet digs a hole within the first second, and the inflow delivers its discharge
    # (2 rows at l0 = 2 cm: 0.04 m²/s), to within the one layer of 2 particles that the
    # window's ends may cut
    assert m["scour_depth_end_m"] > 2 * 0.02
    t0, t1 = m["discharge_window_s"]
    assert abs(m["discharge_in_m2_s"] - 0.04) <= 2 * 0.02**2 / (t1 - t0) + 1e-12
    lines = (out / "scour.csv").read_text().splitlines()
    # every 0.5 s, from the snapshots every 0.25 s
    assert lines[0].split(",") == list(COLUMNS)
    assert [float(r.split(",")[0]) for r in lines[1:]] == pytest.approx([0, 0.5, 1, 1.5, 2],
                                                                           abs=1e-3)
    # the mean d_s before each mark, from the CSV's rows in that span
    t, ds = np.array([[float(v) for v in r.split(",")[:2]] for r in lines[1:]]).T
    span = m["scour_depth_mean_span_s"]
    assert span == pytest.approx(0.5)  # a short run: one sampling interval
    for mark, mean in m["scour_depth_mean_m"].items():
        first, last = (int(np.argmin(np.abs(t - x))) for x in (float(mark) - span, float(mark)))
        near = ds[first:last + 1]
        assert near.size == 2 and mean == pytest.approx(near.mean(), rel=1e-5)  # CSV: 6 digits
        assert m["scour_depth_scatter_m"][mark] == pytest.approx(near.std(), abs=1e-6)
    times = {float(r.split(",")[0]) for r in (out / "profiles.csv").read_text().splitlines()[1:]}
    assert len(times) == 4 and min(times) == 0.0
    for name in ("scour.png", "profiles.png", "snapshot_speed_t2.00.png",
                 "snapshot_volume_fraction_t2.00.png", "snapshot_viscosity_t2.00.png",
                 "snapshot_speed_vectors_t2.00.png"):
        assert (out / name).exists(), name
    # the same judged from the finished folder (a `wcmps run` continued across sessions)
    first = (out / "metrics.json").read_text()
    assert run_cli("validate", "seawall_scour", "--from-run", out, "-q") == code
    again = json.loads((out / "metrics.json").read_text())
    assert again["metrics"] == result["metrics"] and again["run"]["from_run"] == str(out)
    assert first != (out / "metrics.json").read_text()  # it says where it came from
    assert run_cli("validate", "overfall", "--from-run", out, "-q") == 1  # a monitored one
