"""Whole runs: every shipped case takes a few steps; blow-ups stop cleanly (restart:
test_restart.py)."""

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import CASES, run_cli
from wcmps.output.checkpoint import latest_checkpoint, load_checkpoint


@pytest.mark.parametrize("case", sorted(p.name for p in CASES.glob("*.toml")))
def test_every_shipped_case_runs_a_few_steps(tmp_path, case):
    out = tmp_path / "out"
    assert run_cli("run", CASES / case, "-o", out, "-q", "--set", "time.max_steps=5",
                   "--set", "output.vtk_interval=1e-9") == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 5 and summary["status"] == "completed"
    for key in ("physical_time", "wall_time_s", "particle_steps_per_s", "particles", "dt_min",
                "dt_max", "dt_limit_share"):
        assert key in summary
    assert (out / "case.resolved.toml").exists() and (out / "particles.pvd").exists()
    vtk = pytest.importorskip("vtk")
    files = sorted((out / "vtk").glob("*.vtu"))
    assert len(files) >= 2
    r = vtk.vtkXMLUnstructuredGridReader()
    r.SetFileName(str(files[-1]))
    r.Update()
    data = r.GetOutput()
    assert data.GetNumberOfPoints() == sum(summary["particles"].values())
    names = {data.GetPointData().GetArrayName(k) for k in range(data.GetPointData().GetNumberOfArrays())}
    assert {"velocity", "pressure", "number_density", "kind", "phase", "id"} <= names
    if 'phase = "sediment"' in (CASES / case).read_text():
        assert {"volume_fraction", "effective_pressure", "strain_rate", "inertial_number",
                "viscosity"} <= names


def test_blow_up_stops_with_diagnostic_and_keeps_checkpoint(tmp_path, capsys):
    out = tmp_path / "out"
    # A sound speed far below the flow speed: the column explodes.
    code = run_cli("run", CASES / "koshizuka_oka.toml", "-o", out, "-q", "--set", "physics.c0=0.3",
                   "--set", "particles.l0=0.0146", "--set", "output.checkpoint_interval=0.005",
                   "--set", "numerics.speed_limit_factor=1.0")
    assert code == 3
    err = capsys.readouterr().err
    assert "blow-up" in err or "faster than c0" in err or "left the domain" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "blew_up"
    ck = latest_checkpoint(out / "checkpoints")
    assert ck is not None
    arrays, _ = load_checkpoint(ck)
    assert np.isfinite(arrays["u"]).all()


def test_escaped_particles_stop_or_are_removed():
    from wcmps.case.loader import load_case
    from wcmps.errors import BlowUp
    from wcmps.model import Model
    from wcmps.particles import FLUID

    for policy in ("stop", "remove"):
        m = Model(load_case(CASES / "koshizuka_oka.toml", ["particles.l0=0.0146",
                                                            f"numerics.escaped='{policy}'"]))
        P = m.particles
        k = int(np.nonzero(P.kind == FLUID)[0][0])
        gone = int(P.id[k])
        n = P.n
        P.x[k] = [0.3, 1.6]  # above the domain
        m.force_rebuild = True
        if policy == "stop":
            with pytest.raises(BlowUp, match=f"id {gone} at"):
                m.step()
        else:
            m.step()
            assert m.removed == 1 and m.particles.n == n - 1 and gone not in m.particles.id


def test_validate_writes_metrics_report_and_plots(tmp_path, capsys):
    import wcmps

    out = tmp_path / "ko"
    code = run_cli("validate", "koshizuka_oka", "--quick", "-o", out, "--set", "time.end=0.25")
    result = json.loads((out / "metrics.json").read_text())
    assert code == (0 if result["pass"] else 1)
    assert result["case"] == "koshizuka_oka"
    assert result["run"]["overrides"] == ["time.end=0.25"] and "`time.end=0.25`" in (
        out / "report.md").read_text()
    assert "end = 0.25" in (out / "case.resolved.toml").read_text()
    judged = {k: m for k, m in result["metrics"].items() if "tolerance" in m}
    assert {"front_nrmse_pysph", "front_nrmse_dualsphysics"} <= set(judged)
    # The front against the digitised K&O data, computed here from the run's probes.csv
    # (method.md §16): T = t sqrt(2g/L), Z = x_front/L, the column's wall at x = 0; points
    # beyond the tank's far wall (Z = 4) and outside the run's T range left out.
    L, g = 0.146, 9.81
    tab = np.genfromtxt(out / "probes.csv", delimiter=",", names=True)
    T, Z = tab["time"] * np.sqrt(2 * g / L), tab["front"] / L
    data = Path(wcmps.__file__).parent / "validation" / "data"
    refs = {"pysph": np.loadtxt(data / "koshizuka_oka1996/front_pysph_digitisation.csv",
                                delimiter=",", comments=("#", "T")),
            "dualsphysics": np.loadtxt(data / "koshizuka_oka1996/"
                                       "front_dualsphysics_digitisation.txt", skiprows=2)}
    refs["dualsphysics"][:, 0] *= np.sqrt(2 * g / 1.0)  # seconds, for a 1 m column
    for name, ref in refs.items():
        ref = ref[(ref[:, 0] > 0) & (ref[:, 0] <= T[-1]) & (ref[:, 1] < 4.0)]
        assert len(ref) >= 5
        zp = np.interp(ref[:, 0], T, Z)
        want = np.sqrt(np.mean((ref[:, 1] - zp) ** 2)) / ref[:, 1].mean()
        # probes.csv holds 9 digits: ~1e-9 of Z, ~1e-8 of the differences of Z that make
        # the NRMSE
        assert result["metrics"][f"front_nrmse_{name}"]["value"] == pytest.approx(want, rel=1e-6)
    # Physics: no front outruns the shallow-water dam-break front (Ritter, 2 sqrt(g h0) with
    # h0 = 2L: Z = 1 + 2T), and this one starts from rest at the column's face.
    assert np.all(Z <= 1 + 2 * T + 1e-12) and Z[0] == pytest.approx(1.0)
    assert Z[-1] > 2.0  # it has run out (the data: Z ≈ 3 by T = 2.7)
    # It follows the front of the K&O experiment to "good" (NRMSE < 10 %, §16) in the
    # digitisation that records it as measured; the other's header says it may be K&O's
    # MPS curve.
    assert result["metrics"]["front_nrmse_dualsphysics"]["value"] < 0.10
    # reported beside them, without a tolerance: not part of the verdict
    assert "pass" not in result["metrics"]["front_nrmse_vs_ko_mps_1996"]
    assert (out / "front.png").exists() and (out / "report.md").exists()
    assert run_cli("validate", "--list") == 0
    assert "lobovsky" in capsys.readouterr().out
    assert run_cli("validate", "nonsense") == 1


def test_bench_harness_reports_both_cases():
    from wcmps.bench import run_bench

    r = run_bench(sizes=(2000,), steps=2, threads=(1, 2), warmup=1, repeats=1)
    assert {c["case"] for c in r["cases"]} == {"dam_break_2d_water", "erodible_dam_break_2phase"}
    keys = r["thread_speedup"].keys()
    assert keys == r["reference_thread_speedup"].keys() == r["thread_speedup_best"].keys()
    assert all(v > 0 for v in r["reference_thread_speedup"].values())
    for c in r["cases"]:
        assert c["particle_steps_per_s"] > 0 and c["step_cost_in_reference_passes"] > 0
        assert abs(c["particles"] - 2000) < 800
    shares = [c["stage_shares"] for c in r["cases"] if "stage_shares" in c]
    assert len(shares) == 2 and all("strain rate and viscosity" in s for s in shares)


def test_time_step_extremes_see_the_moving_particles_and_flag_non_finite_speeds():
    """max |u| and min ρ over the fluid (walls are not integrated), max η over all (§15);
    a non-finite fluid velocity gives a NaN speed, which stops the run as a blow-up."""
    from wcmps.particles import FLUID, WALL
    from wcmps.stepping import extremes

    u = np.array([[3.0, 4.0], [10.0, 0.0], [0.0, 1.0]])
    kind = np.array([FLUID, WALL, FLUID], np.uint8)
    rho = np.array([1000.0, 1.0, 990.0])
    eta = np.array([1e-3, 5.0, 2e-3])
    assert extremes(u, rho, eta, kind) == (5.0, 990.0, 5.0)
    for bad in (np.nan, np.inf):
        u[2, 0] = bad
        assert np.isnan(extremes(u, rho, eta, kind)[0])


def test_bingham_validation_starts_from_the_analytic_profile():
    """The warm start of the Bingham validation is the steady Bingham channel flow, checked
    against its closed form written here in y, and against the force balance that makes it
    steady: the shear stress μ|u'| + τ_y of the sheared layers equals the body force G |y|
    of the fluid between them and the centre line, and the plug |y| < τ_y/G moves rigidly."""
    from wcmps.case.loader import load_case
    from wcmps.errors import WcmpsError
    from wcmps.model import Model
    from wcmps.particles import FLUID
    from wcmps.validation.registry import _bingham_setup, cases_dir

    user = ("particles.l0=0.05", "time.end=0.2")  # applied after the setup, as `run` does
    case = load_case(cases_dir() / "poiseuille_bingham.toml", _bingham_setup(user) + list(user))
    assert case.particles.l0 == 0.05 and case.time.end == 0.2 and len(case.fluid) == 20
    mat = case.materials.water
    G, h = case.physics.gravity[0] * mat.density, 0.5
    mu, tau = mat.viscosity, mat.yield_stress
    assert (G, mu, tau) == (1.0, 1.0, 0.2)
    P = Model(case).particles
    f = P.kind == FLUID
    assert f.sum() == 20 * 16  # 20 rows, periodic length 16 l0
    y, u = P.x[f, 1], P.u[f, 0]
    yp = tau / G
    exact = G / (2 * mu) * ((h - yp) ** 2 - np.clip(np.abs(y) - yp, 0.0, None) ** 2)
    # the case carries each row's speed to 9 decimals
    np.testing.assert_allclose(u, exact, rtol=0, atol=1e-9)
    assert np.all(P.u[f, 1] == 0.0) and u.max() == pytest.approx((h * G - tau) ** 2 / (2 * mu * G))
    rows = np.unique(np.round(y, 9))
    ur = np.array([u[np.isclose(y, r)].mean() for r in rows])
    # u is quadratic in each sheared layer: its difference quotient between two rows is u'
    # at their midpoint exactly (to the 1e-9 of the speeds over 0.05 between rows: 2e-8 of
    # stresses of 0.2-0.5)
    mid, slope = 0.5 * (rows[1:] + rows[:-1]), np.diff(ur) / np.diff(rows)
    sheared = (np.minimum(np.abs(rows[1:]), np.abs(rows[:-1])) >= yp) & (rows[1:] * rows[:-1] > 0)
    assert sheared.sum() == 10  # six sheared rows on each side
    np.testing.assert_allclose(mu * np.abs(slope[sheared]) + tau, G * np.abs(mid[sheared]),
                               rtol=1e-7)
    plug = np.abs(rows) < yp
    assert plug.sum() >= 6 and np.ptp(ur[plug]) < 1e-12
    with pytest.raises(WcmpsError, match="whole rows"):
        _bingham_setup(("particles.l0=0.03",))


def test_front_delay_recovers_a_known_delay():
    """The K&O report's best constant delay: a reference that is the simulated front 0.2
    later in T gives back 0.2 and an NRMSE of zero."""
    from wcmps.validation.registry import _best_delay

    T = np.linspace(0.0, 4.0, 801)
    Z = 1.0 + 0.3 * T**1.5
    ref_T = np.linspace(0.4, 3.0, 8)
    ref = np.c_[ref_T, 1.0 + 0.3 * (ref_T - 0.2) ** 1.5]
    d = _best_delay(ref, T, Z, L=0.146)
    assert d["best_delay_T"] == pytest.approx(0.2)
    assert d["nrmse_with_best_delay"] < 1e-4
    assert d["best_delay_s"] == pytest.approx(0.2 / np.sqrt(2 * 9.81 / 0.146))


def test_relaxation_starts_the_run_at_rest_from_the_settled_fill(tmp_path):
    """``time.relaxation``: the fill settles first, then u = 0 and t = 0; the gravity ramp
    counts from the relaxation's start (here 0.04 s of a 0.06 s ramp have passed when the run
    starts), and a restart keeps that."""
    from wcmps.case.loader import load_case
    from wcmps.model import Model
    from wcmps.output.vtk import read_vtu

    case = load_case(CASES / "hydrostatic.toml", ["particles.l0=0.02", "physics.gravity_ramp=0.06"])
    m = Model(case)
    x0 = m.particles.x.copy()
    info = m.relax(0.04)
    assert info["steps"] > 0 and info["kinetic_energy_end"] > 0
    assert m.time == 0.0 and m.steps == 0 and not m.particles.u.any()
    assert np.abs(m.particles.x - x0).max() > 0  # settled, not the lattice
    m.step()  # its gravity: the ramp's value 0.04 s in
    s = 0.5 * (1 - np.cos(np.pi * info["time"] / 0.06))
    np.testing.assert_allclose(m.g, s * m.g_full)

    out = tmp_path / "out"
    common = ["-q", "--set", "particles.l0=0.02", "--set", "time.relaxation=0.02",
              "--set", "output.checkpoint_interval=0.01", "--set", "output.vtk_interval=0.01"]
    assert run_cli("run", CASES / "hydrostatic.toml", "-o", out, "--set", "time.end=0.02",
                   *common) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["relaxation"]["steps"] > 0 and abs(summary["relaxation"]["time"] - 0.02) < 1e-3
    assert abs(summary["physical_time"] - 0.02) < 1e-3
    _, fields, t_first = read_vtu(sorted((out / "vtk").glob("*.vtu"))[0])
    assert t_first == 0.0 and not fields["velocity"].any()
    full = tmp_path / "full"
    assert run_cli("run", CASES / "hydrostatic.toml", "-o", full, "--set", "time.end=0.03",
                   *common) == 0
    assert run_cli("restart", out, "--end", "0.03", "-q") == 0
    a, ta = load_checkpoint(latest_checkpoint(full / "checkpoints"))
    b, tb = load_checkpoint(latest_checkpoint(out / "checkpoints"))
    assert ta["steps"] == tb["steps"] and ta["load_start"] == tb["load_start"] <= -0.02 + 1e-9
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
