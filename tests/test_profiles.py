"""`wcmps profiles` and `wcmps compare` (method.md §16)."""

import csv
import json

import numpy as np
import pytest

from conftest import CASES, run_cli


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "out"
    assert run_cli("run", CASES / "koshizuka_oka.toml", "-o", out, "-q", "--set", "particles.l0=0.0146",
                   "--set", "time.end=0.1", "--set", "output.vtk_interval=0.05") == 0
    assert run_cli("profiles", out, "--times", "0.05,0.1") == 0
    return out


def rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_profiles_csv(run_dir):
    r = rows(run_dir / "profiles.csv")
    assert {x["interface"] for x in r} == {"free_surface"}
    assert {float(x["time"]) for x in r} == {0.05, 0.1}
    z = np.array([float(x["elevation"]) for x in r if float(x["time"]) == 0.05])
    assert 0.1 < z.max() <= 0.292 + 0.0146  # the collapsing column is at most its initial height
    assert (run_dir / "profiles.png").exists()


def _write(path, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", "x", "elevation", "interface"])
        w.writerows(rows)


def test_compare_gives_the_nrmse_of_known_profiles(tmp_path, capsys):
    """`wcmps compare` on profiles whose NRMSE (method.md §16) is known in closed form. The
    simulated free surface z = 1 + x/2 on 0 ≤ x ≤ 2 (linear: interpolating it at other x is
    exact), the bed z = 0.1 at 0.5 s; measured at x = 0.25, 0.75, 1.25, 1.75, where the
    simulated z are 1.125, 1.375, 1.625, 1.875 (mean 1.5, variance 0.078125):
    - at 0.5 s the measured surface is z ± δ, alternately: RMSE δ, mean 1.5, NRMSE δ/1.5;
      a point beyond the simulated profile (x = 2.5) is left out;
    - at 1.0 s it is k z: RMSE |k − 1| sqrt(1.5² + 0.078125), NRMSE that over 1.5 k;
    - the bed at 0.5 s measured at 0.12: NRMSE 0.02/0.12;
    - a measured time without a simulated profile (2.0 s) has none."""
    out = tmp_path / "run"
    out.mkdir()
    xs = np.linspace(0.0, 2.0, 9)
    sim = [(t, x, 1 + x / 2, "free_surface") for t in (0.5, 1.0) for x in xs]
    sim += [(0.5, x, 0.1, "bed") for x in xs]
    _write(out / "profiles.csv", sim)
    xm = np.array([0.25, 0.75, 1.25, 1.75])
    zs = 1 + xm / 2
    delta, k = 0.03, 1.2
    meas = [(0.5, x, z + delta * (-1) ** i, "free_surface") for i, (x, z) in enumerate(zip(xm, zs))]
    meas += [(0.5, 2.5, 9.0, "free_surface")]
    meas += [(1.0, x, k * z, "free_surface") for x, z in zip(xm, zs)]
    meas += [(0.5, x, 0.12, "bed") for x in xm]
    meas += [(2.0, x, z, "free_surface") for x, z in zip(xm, zs)]
    measured = tmp_path / "measured.csv"
    _write(measured, meas)
    assert run_cli("compare", out, "--measured", measured) == 0
    res = {(r["time"], r["interface"]): r for r in
           json.loads((out / "compare.json").read_text())["results"]}
    assert res[0.5, "free_surface"]["points"] == 4
    assert res[0.5, "free_surface"]["nrmse"] == pytest.approx(delta / 1.5, rel=1e-9)
    assert res[1.0, "free_surface"]["nrmse"] == pytest.approx(
        (k - 1) * np.sqrt(1.5**2 + 0.078125) / (1.5 * k), rel=1e-9)
    assert res[0.5, "bed"]["nrmse"] == pytest.approx(0.02 / 0.12, rel=1e-9)
    assert res[2.0, "free_surface"]["nrmse"] is None
    assert (out / "compare_free_surface_t0.5.png").exists()


def test_compare_rejects_malformed_file(run_dir, tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("time,x,elevation,interface\n0.05,0.1,abc,free_surface\n")
    assert run_cli("compare", run_dir, "--measured", bad) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "line 2" in err and len(err.strip().splitlines()) == 1
    bad.write_text("t,x,z\n1,2,3\n")
    assert run_cli("compare", run_dir, "--measured", bad) == 2
    assert "expected the columns" in capsys.readouterr().err
    bad.write_text("time,x,elevation,interface\n0.05,0.1,0.2,surface\n")
    assert run_cli("compare", run_dir, "--measured", bad) == 2
    assert "interface" in capsys.readouterr().err
