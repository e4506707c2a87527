"""Open boundaries (method.md §14): insertion at l0 without overlaps, density at the inlet,
removal and the prescribed level at the outlet, the exact accounting, a flow that turns
backwards, and bad sections refused in one line before OUT is touched."""

import json

import numpy as np
import pytest

from conftest import CASES, run_cli
from wcmps.case.loader import load_case
from wcmps.model import Model
from wcmps.particles import FLUID, INFLOW, OUTFLOW

SMALL = ["particles.l0=0.02"]


def _model(*sets):
    return Model(load_case(CASES / "open_channel.toml", SMALL + list(sets)))


def _identity(m):
    for a in m.accounting().values():
        assert a["initial"] + a["entered"] - a["left"] - a["removed"] == a["present"]


def test_insertion_spacing_accounting_and_inlet_density():
    m = _model()
    P, l0 = m.particles, m.l0
    n0_ids = P.next_id
    inlet = []
    while m.time < 1.5:
        before = P.next_id
        info = m.step()
        _identity(m)
        if info.rebuilt and P.next_id > before:  # a layer was added: nothing too close
            new = P.id >= before
            d = np.sqrt(((P.x[new][:, None, :] - P.x[None, ~new, :]) ** 2).sum(-1))
            assert d.min() >= 0.5 * l0
        if m.time > 0.75:
            f = P.kind == FLUID
            sel = f & (P.x[:, 0] > l0) & (P.x[:, 0] < 4 * l0) & (P.x[:, 1] > 1.5 * l0) \
                & (P.x[:, 1] < 0.1 - 1.5 * l0)
            inlet.append(P.nd[sel].mean() / m.n0)
    acc = m.accounting()["water"]
    assert P.next_id > n0_ids and acc["entered"] > 50 and acc["left"] > 50
    assert abs(np.mean(inlet) - 1.0) < 0.02
    # ids unique for the whole run
    assert len(np.unique(P.id)) == P.n
    # the inflow buffer keeps its layers: 4 layers of 5 rows
    assert (P.kind == INFLOW).sum() == 4 * 5


def test_outflow_removes_beyond_the_buffer_and_above_the_level():
    m = _model("outflow.0.level=0.06")
    P, l0 = m.particles, m.l0
    while m.time < 1.0:
        m.step()
        _identity(m)
    m.rebuild()  # what the next step would do first
    beyond = P.x[:, 0] - 1.5
    assert beyond.max() < 4 * l0 + 1e-9 or (P.kind[beyond >= 4 * l0] != OUTFLOW).all()
    assert not ((beyond >= 0) & (P.kind == FLUID)).any()
    assert not ((beyond >= 0) & (P.x[:, 1] > 0.06)).any()
    assert (P.kind == OUTFLOW).sum() > 0
    assert m.accounting()["water"]["left"] > 0


def test_a_flow_turning_backwards_does_not_crash():
    """The fill moves upstream at 0.5 m/s against the inflow: at the outflow the buffer's
    normal velocity is clipped at 0 (it stays, nothing re-enters); fluid pushed back into
    the inflow buffer leaves there; the run goes on and the counts stay exact."""
    m = _model("fluid.0.velocity=[-0.5, 0.0]")
    P = m.particles
    left_at_inflow = 0
    while m.time < 0.4:
        m.step()
        _identity(m)
        out = P.kind == OUTFLOW
        assert (P.u[out, 0] >= 0.0).all()
        assert (P.x[out, 0] >= 1.5).all()
    left_at_inflow = int(m.open.left[0].sum())
    assert left_at_inflow > 0
    assert np.isfinite(P.x).all() and m.u_max < m.case.physics.c0


def test_summary_and_info_carry_the_accounting(tmp_path, capsys):
    out = tmp_path / "run"
    assert run_cli("run", CASES / "open_channel.toml", "-o", out, "-q", "--set",
                   "particles.l0=0.02", "--set", "time.end=0.2") == 0
    acc = json.loads((out / "summary.json").read_text())["accounting"]
    w = acc["water"]
    assert w["initial"] + w["entered"] - w["left"] - w["removed"] == w["present"]
    assert w["entered"] > 0 and acc["sediment"]["present"] == 0
    assert "accounting; water" in (out / "run.log").read_text()
    capsys.readouterr()
    assert run_cli("info", CASES / "open_channel.toml", "--set", "particles.l0=0.02") == 0
    info = json.loads(capsys.readouterr().out)
    sec = info["open_boundaries"]
    assert sec[0]["section"] == "inflow[0]" and sec[0]["discharge_m2_s"] == pytest.approx(0.05)
    assert sec[1]["section"] == "outflow[0]" and sec[1]["level"] == 0.1


@pytest.mark.parametrize("sets,key", [
    (["inflow.0.start=[-0.1, 0.0]", "inflow.0.end=[-0.1, 0.2]"], "inflow[0]"),  # outside
    (["inflow.0.start=[0.0, -0.03]"], "inflow[0]"),  # crosses the bed
    (["inflow.0.velocity=0.0"], "inflow.0.velocity"),
    (["inflow.0.velocity=-0.5"], "inflow.0.velocity"),
    (["inflow.0.depth=0.3"], "inflow.0.depth"),
    (["outflow.0.start=[0.02, 0.0]", "outflow.0.end=[0.02, 0.2]",
      "outflow.0.normal=[-1.0, 0.0]"], "outflow[0]"),  # overlaps the inflow's buffer
    (["inflow.0.normal=[1.0, 0.5]"], "inflow.0.normal"),
])
def test_bad_sections_are_one_line_and_exit_2(tmp_path, capsys, sets, key):
    out = tmp_path / "out"
    args = [a for s in SMALL + sets for a in ("--set", s)]
    capsys.readouterr()
    assert run_cli("run", CASES / "open_channel.toml", "-o", out, *args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0], err
    assert not out.exists()
