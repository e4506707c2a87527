"""Restart is exact: from any kept checkpoint, after kill -9, at any thread count, and the
checkpoints themselves change nothing; a broken checkpoint, a folder in use or a restart that
would change the particle set are refused or worked around with one clear line."""

import json
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import CASES, run_cli
from wcmps.output.checkpoint import list_checkpoints, load_checkpoint
from wcmps.output.lock import FolderLock

SMALL = {
    # two-phase μ(I) bed with the column effective pressure and spray removal (S1's path)
    "erodible_dam_break.toml": ["particles.l0=0.01", "time.end=0.03"],
    # a moving wall (its kinematics and the cross-group boundary density)
    "koshizuka_oka_gate.toml": ["particles.l0=0.0146", "time.end=0.05"],
    # water, extrapolated walls, collisions, the front and energy probes
    "koshizuka_oka.toml": ["particles.l0=0.0146", "time.end=0.05"],
    # open boundaries: buffers moving, entering, leaving; the counters (method.md §14)
    "open_channel.toml": ["particles.l0=0.02", "time.end=0.12"],
    # eos_copy walls, the conservative force, a gravity ramp, a relaxation before t = 0
    "static_bed.toml": ["particles.l0=0.01", "time.relaxation=0.02", "time.end=0.04"],
    # the still bed (physics/still_bed.py): its marks change after the checkpoint restarted from
    "erodible_dam_break.toml+still": ["particles.l0=0.01", "time.end=0.03",
                                      "physics.still_bed_depth=0.025",
                                      "physics.still_bed_time=0.005",
                                      "physics.still_bed_speed=0.05"],
    # particle shifting (physics/shifting.py) at its free surface and interface rules
    "erodible_dam_break.toml+shifting": ["particles.l0=0.01", "time.end=0.03",
                                         "physics.shifting='fickian'"],
}


def _args(name, *extra):
    sets = SMALL[name] + ["output.vtk_interval=0.02", "output.keep_checkpoints=20", *extra]
    return [a for s in sets for a in ("--set", s)]


def _final(out):
    """The final state by particle id, the step count and the probes."""
    arrays, attrs = load_checkpoint(list_checkpoints(out / "checkpoints")[-1][1])
    order = np.argsort(arrays["id"])
    state = {k: arrays[k][order] for k in ("x", "u", "p", "nd", "eta", "id", "kind", "still")}
    probes = (out / "probes.csv").read_text() if (out / "probes.csv").exists() else ""
    # the accounting of open boundaries (§14.3) goes on too
    probes += json.dumps(json.loads((out / "summary.json").read_text()).get("accounting"))
    return state, attrs["steps"], attrs["time"], probes


def _assert_same(a, b):
    sa, na, ta, pa = a
    sb, nb, tb, pb = b
    assert (na, ta) == (nb, tb)
    for k in sa:
        np.testing.assert_array_equal(sa[k], sb[k], err_msg=k)
    assert pa == pb


@pytest.mark.parametrize("name", sorted(SMALL))
def test_restart_from_a_mid_run_checkpoint_equals_the_uninterrupted_run(tmp_path, name):
    """Checkpoints every 0.01 s; the restart goes on from the second one, not the last,
    with the later ones (and their snapshots) written again."""
    full = tmp_path / "full"
    assert run_cli("run", CASES / name.split("+")[0], "-o", full, "-q",
                   *_args(name, "output.checkpoint_interval=0.01")) == 0
    kept = [s for s, _ in list_checkpoints(full / "checkpoints")]
    assert len(kept) >= 3
    reference = _final(full)
    part = tmp_path / "part"
    shutil.copytree(full, part)
    assert run_cli("restart", part, "--from", kept[1], "-q") == 0
    _assert_same(reference, _final(part))
    # the snapshots written after the restart are those of the uninterrupted run
    pvd = lambda out: (out / "particles.pvd").read_text()  # noqa: E731
    assert pvd(full) == pvd(part)


def test_the_summary_times_the_whole_run_across_a_restart(tmp_path):
    """Each checkpoint stores the wall time so far, so that a run restarted from one (after
    a kill, which loses the rest) reports in summary.json the wall time of all its
    segments and the particle-steps/s of the steps it counts: a restart that timed only its
    own segment gave a rate of all the steps over that segment's time."""
    name = "koshizuka_oka.toml"
    full = tmp_path / "full"
    assert run_cli("run", CASES / name.split("+")[0], "-o", full, "-q",
                   *_args(name, "output.checkpoint_interval=0.01")) == 0
    kept = list_checkpoints(full / "checkpoints")
    walls = [load_checkpoint(path)[1]["stats"]["wall_time_s"] for _, path in kept]
    assert all(b > a for a, b in zip(walls, walls[1:])), walls
    part = tmp_path / "part"
    shutil.copytree(full, part)
    assert run_cli("restart", part, "--from", kept[1][0], "-q") == 0
    summary = json.loads((part / "summary.json").read_text())
    stats = load_checkpoint(list_checkpoints(part / "checkpoints")[-1][1])[1]["stats"]
    assert summary["wall_time_s"] > walls[1]
    assert summary["particle_steps_per_s"] * summary["wall_time_s"] == pytest.approx(
        stats["particle_steps"], rel=1e-12)


def test_checkpoints_do_not_change_the_run(tmp_path):
    name = "koshizuka_oka.toml"
    a, b = tmp_path / "a", tmp_path / "b"
    assert run_cli("run", CASES / name, "-o", a, "-q", *_args(name, "output.checkpoint_interval=0.007")) == 0
    assert run_cli("run", CASES / name, "-o", b, "-q", *_args(name)) == 0
    _assert_same(_final(a), _final(b))


def test_the_thread_count_does_not_change_the_run(tmp_path):
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one thread only")
    name = "erodible_dam_break.toml"
    one, two = tmp_path / "one", tmp_path / "two"
    assert run_cli("run", CASES / name, "-o", one, "-q", "--threads", "1", *_args(name)) == 0
    assert run_cli("run", CASES / name, "-o", two, "-q", "--threads", "2", *_args(name)) == 0
    _assert_same(_final(one), _final(two))


def _wcmps(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "wcmps", *map(str, args)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, **kw)


def test_kill_9_mid_run_then_restart_equals_the_uninterrupted_run(tmp_path):
    """The run is killed while it runs (after its third checkpoint, wherever it then is,
    a checkpoint write included); the restart from what it left gives the same bits."""
    name = "koshizuka_oka.toml"
    common = _args(name, "output.checkpoint_interval=0.005", "time.end=0.08")
    full = tmp_path / "full"
    assert run_cli("run", CASES / name, "-o", full, "-q", *common) == 0
    killed = tmp_path / "killed"
    proc = _wcmps("run", CASES / name, "-o", killed, "-q", *common)
    deadline = time.monotonic() + 120
    while len(list_checkpoints(killed / "checkpoints")) < 3:
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "no checkpoints"
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (killed / "summary.json").exists(), "the run ended before the kill"
    assert run_cli("restart", killed, "-q") == 0
    _assert_same(_final(full), _final(killed))


# -- broken checkpoints, folders in use, changes a restart must refuse ---------------------

@pytest.fixture
def finished(tmp_path):
    out = tmp_path / "run"
    assert run_cli("run", CASES / "koshizuka_oka.toml", "-o", out, "-q",
                   *_args("koshizuka_oka.toml", "output.checkpoint_interval=0.01",
                          "time.end=0.03")) == 0
    return out


def test_a_corrupt_latest_checkpoint_is_named_and_the_previous_one_used(finished, capsys):
    kept = list_checkpoints(finished / "checkpoints")
    last = kept[-1][1]
    data = last.read_bytes()
    last.write_bytes(data[: len(data) // 3])  # truncated, as by a full disk
    reference = finished.parent / "reference"  # the same run without the broken file
    shutil.copytree(finished, reference)
    (reference / "checkpoints" / last.name).unlink()
    assert run_cli("restart", reference, "-q") == 0
    capsys.readouterr()
    assert run_cli("restart", finished) == 0
    err = capsys.readouterr().err
    assert last.name in err and "not a readable checkpoint" in err
    assert (finished / "checkpoints" / (last.name + ".corrupt")).exists()
    _assert_same(_final(reference), _final(finished))


def test_no_readable_checkpoint_is_one_line_and_exit_2(finished, capsys):
    for _, p in list_checkpoints(finished / "checkpoints"):
        p.write_bytes(b"not hdf5")
    capsys.readouterr()
    assert run_cli("restart", finished, "-q") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("wcmps: error:") and "no readable checkpoint" in err[-1]


def test_temporary_files_of_a_killed_write_are_removed(finished):
    stale = [finished / "checkpoints" / ".ckpt_000000999.h5.tmp-12345",
             finished / ".summary.json.tmp-777"]
    for p in stale:
        p.write_bytes(b"half")
    assert run_cli("restart", finished, "--end", "0.035", "-q") == 0
    assert not any(p.exists() for p in stale)


def test_a_folder_in_use_is_refused(finished, capsys):
    with FolderLock(finished):
        capsys.readouterr()
        assert run_cli("restart", finished, "-q") == 2
        assert "in use by a running wcmps" in capsys.readouterr().err
    assert run_cli("restart", finished, "--end", "0.035", "-q") == 0  # free again


def test_a_live_run_holds_its_folder(tmp_path):
    out = tmp_path / "live"
    proc = _wcmps("run", CASES / "koshizuka_oka.toml", "-o", out, "-q",
                  *_args("koshizuka_oka.toml", "time.end=0.5"))
    deadline = time.monotonic() + 120
    while not (out / "checkpoints").exists():
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.01)
    second = subprocess.run([sys.executable, "-m", "wcmps", "restart", str(out), "-q"],
                            capture_output=True, text=True)
    proc.kill()
    proc.wait()
    assert second.returncode == 2, second.stderr
    assert "in use by a running wcmps" in second.stderr


@pytest.mark.parametrize("override,key", [("particles.l0=0.01", "particles.l0"),
                                          ("fluid.0.max=[0.1,0.2]", "fluid.0.max"),
                                          ("materials.water.density=1020", "materials.water.density")])
def test_restart_refuses_to_change_the_particle_set(finished, capsys, override, key):
    before = (finished / "case.resolved.toml").read_text()
    capsys.readouterr()
    assert run_cli("restart", finished, "--set", override, "-q") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and key in err
    assert (finished / "case.resolved.toml").read_text() == before


def test_a_refused_restart_from_an_older_checkpoint_removes_nothing(finished):
    kept = list_checkpoints(finished / "checkpoints")
    assert len(kept) >= 2
    assert run_cli("restart", finished, "--from", kept[0][0], "--set", "particles.l0=0.01",
                   "-q") == 2
    assert list_checkpoints(finished / "checkpoints") == kept


def test_restart_may_change_the_end_and_the_outputs(finished):
    assert run_cli("restart", finished, "--end", "0.04", "--set", "output.vtk_interval=0.005",
                   "-q") == 0
    summary = json.loads((finished / "summary.json").read_text())
    assert summary["physical_time"] >= 0.04 - 1e-9


def test_a_blow_up_before_the_first_checkpoint_says_so(tmp_path, capsys):
    out = tmp_path / "out"
    code = run_cli("run", CASES / "koshizuka_oka.toml", "-o", out, "--set", "physics.c0=0.3",
                   "--set", "particles.l0=0.0146", "--set", "numerics.speed_limit_factor=1.0",
                   "--set", "output.checkpoint_interval=10")
    assert code == 3
    err = capsys.readouterr().err
    assert "no checkpoint had been written yet" in err
    assert "last good checkpoint is kept" not in err
