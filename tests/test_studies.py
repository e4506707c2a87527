"""`wcmps sweep | converge | calibrate` (src/wcmps/studies): the plan of a study, runs on a
real Dask LocalCluster, resume after a killed study, failures recorded, bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from wcmps.cli import main
from wcmps.errors import CaseError
from wcmps.studies import plan, runner, table
from wcmps.studies.converge import richardson

CASES = Path(__file__).resolve().parents[1] / "cases"
POISEUILLE = str(CASES / "poiseuille.toml")
TINY = ["time.end=0.02", "output.vtk_interval=0.01", "output.checkpoint_interval=0.01"]


def _sets(texts):
    return [a for t in texts for a in ("--set", t)]


def test_values_split_outside_brackets_and_quotes():
    assert plan.split_values("1.0, 2") == ["1.0", "2"]
    assert plan.split_values("[1.0, 0.0],[2.0, 0.0]") == ["[1.0, 0.0]", "[2.0, 0.0]"]
    assert plan.split_values("'a,b','c'") == ["'a,b'", "'c'"]
    assert plan.split_values('"a\\",b","c"') == ['"a\\",b"', '"c"']


def test_grid_is_the_cartesian_product_in_a_fixed_order():
    axes = plan.parse_axes(["materials.sediment.mu1=0.35,0.38,0.42", "particles.l0=0.01,0.0075"],
                           None)
    pts = plan.points(axes)
    assert len(pts) == 6 and len({tuple(p.items()) for p in pts}) == 6
    assert pts[0] == {"materials.sediment.mu1": "0.35", "particles.l0": "0.01"}
    names = plan.run_names(pts)
    assert names[0] == "mu1=0.35_l0=0.01" and len(set(names)) == 6


def test_latin_hypercube_puts_one_point_in_every_slice():
    n = 17
    u = plan.latin_hypercube(n, 3, seed=4)
    for d in range(3):
        assert sorted(np.floor(u[:, d] * n).astype(int)) == list(range(n))
    axes = plan.parse_axes(["physics.c0=10:20", "particles.l0=0.01:0.02"], n)
    pts = plan.points(axes, n, seed=4)
    c0 = np.array([float(p["physics.c0"]) for p in pts])
    assert c0.min() >= 10 and c0.max() <= 20
    assert sorted(np.floor((c0 - 10) / 10 * n).astype(int)) == list(range(n))
    assert plan.points(axes, n, seed=4) == pts  # the same command, the same runs


def test_colliding_names_get_a_hash():
    names = plan.run_names([{"a.x": "1", "b.x": "2"}, {"a.x": "1", "c.x": "2"}])
    assert len(set(names)) == 2


@pytest.mark.parametrize("grid, what", [
    (["particles.l0"], "expected KEY=V1,V2"),
    (["particles.l0="], "none empty"),
    (["particles.l0=0.01,,0.02"], "none empty"),
    (["particles.l0=0.01:0.02"], "give --samples"),
    (["l0=0.01,0.02"], "dotted key"),
    (["particles.l0=0.02:0.01"], "LO < HI"),
    (["particles.l0=0.01,0.01"], "twice"),
    (["materials.water.viscositty=1,2"], "unknown key"),
    (["materials.water.viscosity=1,abc"], "valid number"),
])
def test_bad_grid_is_exit_2_and_writes_nothing(tmp_path, capsys, grid, what):
    out = tmp_path / "study"
    args = ["sweep", POISEUILLE, "-o", str(out)] + [a for g in grid for a in ("--grid", g)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "--grid" in err and what in err, err
    assert not out.exists()


def test_samples_need_ranges(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sweep", POISEUILLE, "-o", str(out), "--grid", "physics.c0=10,20",
                 "--samples", "4"]) == 2
    assert "KEY=LO:HI" in capsys.readouterr().err and not out.exists()


def _kinetic(folder: Path) -> float:
    return json.loads((folder / "summary.json").read_text())["kinetic_energy"]


def test_sweep_on_a_local_cluster_runs_what_wcmps_run_runs(tmp_path):
    """Two runs through a real LocalCluster; each is the run `wcmps run` makes with the same
    overrides (to the bit), the table has a row per run with its summary and metrics."""
    out = tmp_path / "study"
    args = ["sweep", POISEUILLE, "-o", str(out), "--grid", "materials.water.viscosity=1.0,2.0",
            "--workers", "2"] + _sets(TINY)
    assert main(args) == 0
    rows = table.read_csv(out / "results.csv")
    assert [r["run"] for r in rows] == ["viscosity=1.0", "viscosity=2.0"]
    assert all(r["status"] == "completed" for r in rows)
    assert float(rows[0]["metrics.l2_error_over_umax"]) > 0
    assert (out / "plots" / "metrics.l2_error_over_umax_vs_materials.water.viscosity.png").exists()
    # the same runs directly
    for r in rows:
        direct = tmp_path / f"direct_{r['run']}"
        assert main(["run", POISEUILLE, "-o", str(direct), "-q", "--set",
                     f"materials.water.viscosity={r['materials.water.viscosity']}"]
                    + _sets(TINY)) == 0
        assert _kinetic(direct) == _kinetic(out / "runs" / r["run"])
        assert float(r["summary.kinetic_energy"]) == pytest.approx(_kinetic(direct), rel=1e-15)
    assert _kinetic(out / "runs" / "viscosity=1.0") != _kinetic(out / "runs" / "viscosity=2.0")


def test_a_run_that_blows_up_is_recorded_and_the_study_goes_on(tmp_path):
    out = tmp_path / "study"
    args = ["sweep", POISEUILLE, "-o", str(out), "--grid",
            "physics.gravity=[1.0, 0.0],[1e9, 0.0]", "--workers", "2"] + _sets(TINY)
    assert main(args) == 1  # not every run completed
    rows = {r["physics.gravity"]: r for r in table.read_csv(out / "results.csv")}
    assert rows["[1.0, 0.0]"]["status"] == "completed"
    bad = rows["[1e9, 0.0]"]
    assert bad["status"] == "blew_up" and bad["message"]
    # a second attempt runs only the failed one again
    done = runner.read_result(out / "runs" / rows["[1.0, 0.0]"]["run"])
    assert main(args) == 1
    assert runner.read_result(out / "runs" / rows["[1.0, 0.0]"]["run"]) == done
    # the same folder for runs of other overrides is refused, before anything runs
    assert main(args + ["--set", "physics.c0=3.0"]) == 2
    assert runner.read_result(out / "runs" / rows["[1.0, 0.0]"]["run"]) == done


def test_a_killed_study_resumes_and_ends_as_if_never_stopped(tmp_path):
    """kill -9 of the study while its second run is under way: that run stops too (its
    folder is free), the re-run leaves the first run alone and continues the second from its
    checkpoint, to the same bits as the run made at once."""
    out = tmp_path / "study"
    sets = ["output.vtk_interval=0.1", "output.checkpoint_interval=0.05"]
    args = ["sweep", POISEUILLE, "-o", str(out), "--grid", "time.end=0.02,1.5",
            "--workers", "1"] + _sets(sets)
    proc = subprocess.Popen([sys.executable, "-m", "wcmps"] + args, stderr=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL)
    first, second = out / "runs" / "end=0.02", out / "runs" / "end=1.5"
    t0 = time.time()
    while time.time() - t0 < 240:
        ck = list((second / "checkpoints").glob("ckpt_*.h5")) if second.exists() else []
        if runner.read_result(first) and len(ck) >= 2:
            break
        if proc.poll() is not None:
            pytest.fail("the study ended before it could be killed")
        time.sleep(0.05)
    else:
        pytest.fail("the second run never got under way")
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert runner.read_result(second) is None
    # the orphaned run notices and lets go of its folder
    from wcmps.output.lock import FolderLock

    t0 = time.time()
    while True:
        try:
            FolderLock(second).acquire().release()
            break
        except CaseError:
            assert time.time() - t0 < 20, "the killed study's run is still running"
            time.sleep(0.2)
    first_result = runner.read_result(first)
    assert main(args) == 0
    assert runner.read_result(first) == first_result
    res = runner.read_result(second)
    assert res["status"] == "completed" and res["resumed"]
    direct = tmp_path / "direct"
    assert main(["run", POISEUILLE, "-o", str(direct), "-q", "--set", "time.end=1.5"]
                + _sets(sets)) == 0
    assert _kinetic(second) == _kinetic(direct)
    assert len(table.read_csv(out / "results.csv")) == 2


def test_richardson_recovers_order_and_limit():
    h = [0.04, 0.02, 0.01]
    f = [3.0 + 5.0 * x**2 for x in h]
    r = richardson(h, f)
    assert r["convergence"] == "monotonic"
    assert r["observed_order"] == pytest.approx(2.0, rel=1e-9)
    assert r["richardson"] == pytest.approx(3.0, rel=1e-9)
    # GCI = 1.25 |f2 - f1| / (r^p - 1)
    assert r["uncertainty"] == pytest.approx(1.25 * 5.0 * (0.02**2 - 0.01**2) / 3.0, rel=1e-9)
    e = richardson(h, [2.0 * x**0.77 for x in h])  # an error tending to zero
    assert e["power_fit"] == pytest.approx(0.77, rel=1e-9)
    assert e["observed_order"] == pytest.approx(0.77, rel=1e-9)
    assert e["richardson"] == pytest.approx(0.0, abs=1e-12)
    osc = richardson(h, [1.0, 1.2, 0.9])
    assert osc["convergence"] == "oscillatory" and osc["observed_order"] is None
    assert osc["uncertainty"] == pytest.approx(0.15)
    assert richardson(h, [1.0, 1.1, 1.3])["convergence"] == "divergent"
    same = richardson(h, [1.3, 1.0, 1.0])  # the two finest agree
    assert same["convergence"] == "converged" and same["richardson"] == 1.0


def test_table_flattens_metrics_and_summary():
    res = {"status": "completed", "summary": {"wall_time_s": 2.0, "particles": {"fluid": 3}},
           "metrics": {"runout": {"value": 0.1, "simulated": 1.2, "pass": True},
                       "front_at": {"0.5": 0.3}, "lists": {"value": [1, 2]}}}
    r = table.row("a", {"k.x": "1"}, res)
    assert r["wall_time_s"] == 2.0 and r["summary.particles.fluid"] == 3
    assert r["metrics.runout"] == 0.1 and r["metrics.runout.simulated"] == 1.2
    assert r["metrics.runout.pass"] is True and r["metrics.front_at.0.5"] == 0.3
    assert not any(k.startswith("metrics.lists") for k in r)


def test_eta_follows_the_runs_under_way(tmp_path):
    from wcmps.studies.sweep import Run, _eta

    a, b = tmp_path / "a", tmp_path / "b"
    for f in (a, b):
        f.mkdir()
    (a / "run.log").write_text("x INFO t = 0.1 s (10 %), 300 steps/s, ETA 90 s\n"
                               "x INFO t = 0.2 s (20 %), 300 steps/s, ETA 80 s\n")
    runs = [Run("a", {}, a), Run("b", {}, b), Run("c", {}, tmp_path / "c")]
    # a under way (80 s left), b and c waiting, one worker free after a: 80 + 2 x 30 s
    assert _eta(runs, [30.0], 1, since=0.0) == ", ETA 2 min 20 s"
    assert _eta(runs, [30.0], 1, since=time.time() + 10) == ", ETA 1 min 30 s"  # a stale log
    assert _eta(runs, [], 1, since=0.0) == ", the runs under way done in 1 min 20 s"
    runs[1].result = runs[2].result = {"status": "completed"}
    assert _eta(runs, [30.0], 2, since=0.0) == ", ETA 1 min 20 s"


def test_converge_runs_the_levels_and_extrapolates_their_values(tmp_path):
    out = tmp_path / "conv"
    args = ["converge", POISEUILLE, "-o", str(out), "--ratio", "1.5"] + _sets(TINY)
    assert main(args + ["--metric", "l2_error_over_umax"]) == 0
    rep = json.loads((out / "converge.json").read_text())
    assert rep["l0"] == [0.05, 0.05 / 1.5, 0.05 / 2.25]
    rows = table.read_csv(out / "results.csv")
    assert [float(r["particles.l0"]) for r in rows] == rep["l0"]
    vals = [float(r["metrics.l2_error_over_umax"]) for r in rows]
    got = rep["metrics"]["l2_error_over_umax"]
    assert got == json.loads(json.dumps(richardson(rep["l0"], vals)))
    assert (out / "plots" / "convergence_l2_error_over_umax.png").exists()
    assert main(args + ["--metric", "no_such_metric"]) == 2  # named, after the runs


def test_calibrate_keeps_every_trial_and_resumes(tmp_path):
    """Trials on a coarse collapse against the profiles of one at mu1 = 0.40: the best is the
    trial with the least NRMSE, and a larger budget adds only the new trials."""
    case = str(CASES / "granular_collapse.toml")
    sets = ["particles.l0=0.0125", "time.end=0.1", "output.vtk_interval=0.05"]
    ref = tmp_path / "ref"
    assert main(["run", case, "-o", str(ref), "-q", "--set", "materials.sediment.mu1=0.40"]
                + _sets(sets)) == 0
    assert main(["profiles", str(ref), "--times", "0.05,0.1"]) == 0
    out = tmp_path / "cal"
    args = ["calibrate", case, "-o", str(out), "--measured", str(ref / "profiles.csv"),
            "--param", "materials.sediment.mu1=0.3:0.5", "--workers", "2"] + _sets(sets)
    assert main(args + ["--budget", "4"]) == 0
    rows = table.read_csv(out / "results.csv")
    assert len(rows) == 4 and all(r["status"] == "completed" for r in rows)
    best = json.loads((out / "best.json").read_text())
    nrmse = {r["run"]: float(r["compare.nrmse_mean"]) for r in rows}
    assert best["nrmse_mean"] == min(nrmse.values())
    assert nrmse[f"trial-{best['trial']:03d}"] == best["nrmse_mean"]
    assert list((out).glob("best_compare_*.png"))
    before = {r["run"]: runner.read_result(out / "runs" / r["run"]) for r in rows}
    assert main(args + ["--budget", "5"]) == 0
    rows = table.read_csv(out / "results.csv")
    assert len(rows) == 5
    assert all(runner.read_result(out / "runs" / n) == res for n, res in before.items())


def test_sweep_on_an_existing_scheduler(tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=None) as cluster:
        out = tmp_path / "study"
        assert main(["sweep", POISEUILLE, "-o", str(out), "--grid", "physics.c0=20.0,25.0",
                     "--scheduler", cluster.scheduler_address] + _sets(TINY)) == 0
        assert len(cluster.scheduler.workers) == 1  # the study leaves the cluster up
    rows = table.read_csv(out / "results.csv")
    assert [r["status"] for r in rows] == ["completed", "completed"]


def test_samples_run_latin_hypercube_points(tmp_path):
    out = tmp_path / "study"
    assert main(["sweep", POISEUILLE, "-o", str(out), "--grid", "physics.c0=15:25",
                 "--samples", "2", "--seed", "3"] + _sets(TINY)) == 0
    rows = table.read_csv(out / "results.csv")
    c0 = sorted(float(r["physics.c0"]) for r in rows)
    assert 15 <= c0[0] < 20 <= c0[1] <= 25  # one in each half
    for r in rows:
        case = (out / "runs" / r["run"] / "case.resolved.toml").read_text()
        assert f"c0 = {float(r['physics.c0'])!r}" in case


def test_one_at_a_time_varies_each_key_alone_around_the_case(tmp_path):
    axes = plan.parse_axes(["a.x=1,2,3", "b.y=5,6"], None)
    pts, names = plan.one_at_a_time(axes, {"a.x": "2", "b.y": "5"})
    assert names == ["base", "x=1", "x=3", "y=6"]
    assert pts == [{"a.x": "2", "b.y": "5"}, {"a.x": "1", "b.y": "5"},
                   {"a.x": "3", "b.y": "5"}, {"a.x": "2", "b.y": "6"}]
    out = tmp_path / "oat"
    assert main(["sweep", POISEUILLE, "-o", str(out), "--one-at-a-time", "--grid",
                 "materials.water.viscosity=1.0,2.0", "--grid", "physics.c0=12.0"]
                + _sets(TINY)) == 0
    rows = {r["run"]: r for r in table.read_csv(out / "results.csv")}
    assert list(rows) == ["base", "viscosity=2.0", "c0=12.0"]
    assert rows["c0=12.0"]["materials.water.viscosity"] == "1.0"  # the case's value
    direct = tmp_path / "direct"
    assert main(["run", POISEUILLE, "-o", str(direct), "-q"] + _sets(TINY)) == 0
    assert _kinetic(out / "runs" / "base") == _kinetic(direct)
