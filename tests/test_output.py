"""Tests for VTK/PVD output, HDF5 checkpoints and atomic file replacement."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from wcmps.output.atomic import atomic_write, atomic_write_bytes, atomic_write_text
from wcmps.output.checkpoint import (
    checkpoint_name,
    latest_checkpoint,
    load_checkpoint,
    prune_checkpoints,
    save_checkpoint,
)
from wcmps.output.vtk import PVDWriter, write_vtu

vtkIOXML = pytest.importorskip("vtkmodules.vtkIOXML")
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402

VTK_VERTEX = 1


def read_vtu(path: Path):
    """Read a .vtu file, failing on any error VTK reports (it does not raise)."""
    reader = vtkIOXML.vtkXMLUnstructuredGridReader()
    errors = []
    reader.AddObserver("ErrorEvent", lambda obj, event: errors.append(event))
    reader.SetFileName(str(path))
    reader.Update()
    assert errors == [] and reader.GetErrorCode() == 0
    return reader.GetOutput()


def point_array(grid, name: str) -> np.ndarray:
    arr = grid.GetPointData().GetArray(name)
    assert arr is not None, f"missing point array {name!r}"
    return vtk_to_numpy(arr)


def leftovers(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if ".tmp-" in p.name]


# --- atomic writes -----------------------------------------------------------


def test_atomic_write_text_and_bytes(tmp_path):
    target = tmp_path / "a.txt"
    atomic_write_text(target, "first\n")
    assert target.read_text() == "first\n"
    atomic_write_bytes(target, b"\x00\x01second")
    assert target.read_bytes() == b"\x00\x01second"
    assert leftovers(tmp_path) == []


def test_atomic_write_failure_keeps_old_file(tmp_path):
    target = tmp_path / "state.bin"
    target.write_bytes(b"old contents")
    seen = []

    def broken(tmp: Path) -> None:
        seen.append(tmp)
        tmp.write_bytes(b"partial")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError, match="disk on fire"):
        atomic_write(target, broken)
    assert target.read_bytes() == b"old contents"
    assert seen[0].parent == tmp_path
    assert seen[0].name == f".state.bin.tmp-{os.getpid()}"
    assert leftovers(tmp_path) == []


def test_atomic_write_failure_before_file_created(tmp_path):
    target = tmp_path / "new.txt"

    def broken(tmp: Path) -> None:
        raise ValueError("nothing written")

    with pytest.raises(ValueError):
        atomic_write(target, broken)
    assert not target.exists()
    assert leftovers(tmp_path) == []


# --- VTU ---------------------------------------------------------------------


def test_vtu_2d_roundtrip(tmp_path):
    rng = np.random.default_rng(0)
    n = 37
    pts = rng.random((n, 2))
    data = {
        "pressure": rng.standard_normal(n),
        "velocity": rng.standard_normal((n, 2)),
        "id": np.arange(n, dtype=np.int64),
        "kind": rng.integers(0, 3, n).astype(np.int32),
        "free_surface": rng.random(n) > 0.5,
        "phase": rng.integers(0, 255, n).astype(np.uint8),
        "cell": rng.integers(0, 2**32 - 1, n, dtype=np.uint32),
        "sign": rng.integers(-100, 100, n).astype(np.int8),
        "density32": rng.random(n).astype(np.float32),
    }
    path = tmp_path / "snap.vtu"
    write_vtu(path, pts, data, time=0.125)

    head = path.read_bytes()[:2000]
    assert b'encoding="raw"' in head and b'header_type="UInt64"' in head

    grid = read_vtu(path)
    assert grid.GetNumberOfPoints() == n
    assert grid.GetNumberOfCells() == n
    got_pts = vtk_to_numpy(grid.GetPoints().GetData())
    np.testing.assert_array_equal(got_pts[:, :2], pts)
    np.testing.assert_array_equal(got_pts[:, 2], 0.0)
    assert {grid.GetCellType(i) for i in range(n)} == {VTK_VERTEX}
    assert grid.GetCell(5).GetPointId(0) == 5

    vel = point_array(grid, "velocity")
    assert vel.shape == (n, 3)
    np.testing.assert_array_equal(vel[:, :2], data["velocity"])
    np.testing.assert_array_equal(vel[:, 2], 0.0)

    expected_dtype = {"free_surface": np.uint8}
    for name in ["pressure", "id", "kind", "free_surface", "phase", "cell", "sign", "density32"]:
        got = point_array(grid, name)
        want = data[name]
        assert got.dtype == expected_dtype.get(name, want.dtype), name
        np.testing.assert_array_equal(got, want.astype(got.dtype))

    tv = grid.GetFieldData().GetArray("TimeValue")
    assert tv is not None and tv.GetNumberOfTuples() == 1
    assert tv.GetValue(0) == 0.125


def test_vtu_3d_float32_no_time(tmp_path):
    rng = np.random.default_rng(1)
    n = 10
    pts = rng.random((n, 3)).astype(np.float32)
    vel = rng.standard_normal((n, 3)).astype(np.float32)
    path = tmp_path / "snap3d.vtu"
    write_vtu(path, pts, {"u": vel, "big": np.arange(n, dtype=">f8")})

    grid = read_vtu(path)
    got_pts = vtk_to_numpy(grid.GetPoints().GetData())
    assert got_pts.dtype == np.float32
    np.testing.assert_array_equal(got_pts, pts)
    np.testing.assert_array_equal(point_array(grid, "u"), vel)
    # Big-endian input is written little-endian as the header declares.
    np.testing.assert_array_equal(point_array(grid, "big"), np.arange(n, dtype=float))
    assert grid.GetFieldData().GetArray("TimeValue") is None


def test_vtu_empty(tmp_path):
    path = tmp_path / "empty.vtu"
    write_vtu(
        path,
        np.zeros((0, 2)),
        {"p": np.zeros(0), "u": np.zeros((0, 2)), "flag": np.zeros(0, dtype=bool)},
        time=3.0,
    )
    grid = read_vtu(path)
    assert grid.GetNumberOfPoints() == 0
    assert grid.GetNumberOfCells() == 0
    assert grid.GetFieldData().GetArray("TimeValue").GetValue(0) == 3.0
    ET.fromstring(path.read_bytes().split(b"<AppendedData")[0] + b"</VTKFile>")


def test_vtu_rejects_bad_input(tmp_path):
    path = tmp_path / "bad.vtu"
    with pytest.raises(ValueError):
        write_vtu(path, np.zeros((4, 4)), {})
    with pytest.raises(ValueError):
        write_vtu(path, np.zeros((4, 2)), {"p": np.zeros(3)})
    with pytest.raises(TypeError):
        write_vtu(path, np.zeros((4, 2)), {"z": np.zeros(4, dtype=complex)})
    assert not path.exists()
    assert leftovers(tmp_path) == []


# --- PVD ---------------------------------------------------------------------


def pvd_entries(path: Path) -> list[tuple[float, str]]:
    root = ET.parse(path).getroot()
    assert root.get("type") == "Collection"
    return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]


def test_pvd_add_load_truncate(tmp_path):
    pvd_path = tmp_path / "fluid.pvd"
    pvd = PVDWriter(pvd_path)
    times = [0.0, 0.1, 0.2, 0.30000000000000004]
    for i, t in enumerate(times):
        name = f"vtk/fluid_{i:06d}.vtu"
        pvd.add(t, name)
        assert pvd_entries(pvd_path)[-1] == (t, name)
    expected = [(t, f"vtk/fluid_{i:06d}.vtu") for i, t in enumerate(times)]
    assert pvd.entries == expected
    assert pvd_entries(pvd_path) == expected

    resumed = PVDWriter.load(pvd_path)
    assert resumed.entries == expected
    dropped = resumed.truncate_after(0.1)
    assert dropped == expected[2:]
    assert resumed.entries == expected[:2]
    assert pvd_entries(pvd_path) == expected[:2]

    # Re-adding a file name after a restart replaces rather than duplicates it.
    resumed.add(0.2, "vtk/fluid_000002.vtu")
    resumed.add(0.2, "vtk/fluid_000002.vtu")
    assert pvd_entries(pvd_path) == expected[:3]
    assert leftovers(tmp_path) == []


def test_pvd_escapes_names(tmp_path):
    pvd = PVDWriter(tmp_path / "odd.pvd")
    pvd.add(1.5, 'a&b "c" <d>.vtu')
    assert PVDWriter.load(tmp_path / "odd.pvd").entries == [(1.5, 'a&b "c" <d>.vtu')]


# --- checkpoints -------------------------------------------------------------


def sample_state():
    rng = np.random.default_rng(42)
    arrays = {
        "x": rng.standard_normal((50, 2)),
        "rho32": rng.random(50).astype(np.float32),
        "ids": np.arange(50, dtype=np.int64),
        "kind": rng.integers(0, 4, 50).astype(np.int8),
        "mask": rng.random(50) > 0.3,
        "u16": np.arange(7, dtype=np.uint16),
        "u64": np.array([2**64 - 1, 0], dtype=np.uint64),
        "big_endian": np.arange(5, dtype=">f8"),
        "scalar": np.array(3.5),
        "empty": np.zeros((0, 3)),
        "special": np.array([np.nan, -0.0, np.inf, -np.inf, 5e-324]),
    }
    attrs = {
        "step": 1200,
        "time": 0.1 + 0.2,
        "case": "dam_break",
        "restarted": False,
        "gravity": [0.0, -9.81],
        "shape": [20, 40],
        "flags": [True, False],
        "mixed": [1, 2.5, "x"],
        "empty_list": [],
        "nothing": None,
        "huge": 2**70,
        "json": "a user key that clashes with the storage key",
        "config": {"kernel": {"re": 3.1, "name": "wendland"}, "sizes": [1, [2, 3]]},
        "np_scalar": np.float32(0.5),
    }
    return arrays, attrs


def test_checkpoint_roundtrip_bit_exact(tmp_path):
    arrays, attrs = sample_state()
    path = tmp_path / checkpoint_name(1200)
    save_checkpoint(path, arrays, attrs)
    got_arrays, got_attrs = load_checkpoint(path)

    assert list(got_arrays) == list(arrays)
    for name, a in arrays.items():
        g = got_arrays[name]
        assert g.dtype == a.dtype, name
        assert g.shape == a.shape, name
        assert g.tobytes() == a.tobytes(), name

    expected = dict(attrs, np_scalar=0.5)
    assert list(got_attrs) == list(expected)
    assert got_attrs == expected
    for key, value in expected.items():
        assert type(got_attrs[key]) is type(value), key
    assert leftovers(tmp_path) == []


def test_checkpoint_failed_save_keeps_previous(tmp_path):
    arrays, attrs = sample_state()
    path = tmp_path / checkpoint_name(5)
    save_checkpoint(path, arrays, attrs)
    before = path.read_bytes()
    with pytest.raises(TypeError):
        save_checkpoint(path, {"bad": np.array([object()], dtype=object)}, {})
    assert path.read_bytes() == before
    assert leftovers(tmp_path) == []


def test_checkpoint_names_latest_and_prune(tmp_path):
    assert checkpoint_name(42) == "ckpt_000000042.h5"
    assert latest_checkpoint(tmp_path) is None
    assert latest_checkpoint(tmp_path / "missing") is None

    for step in [100, 5, 2000, 30]:
        save_checkpoint(tmp_path / checkpoint_name(step), {"a": np.zeros(1)}, {"step": step})
    # Files that only look similar must be ignored.
    (tmp_path / "ckpt_notes.h5").write_text("x")
    (tmp_path / f".{checkpoint_name(9999)}.tmp-123").write_text("x")

    latest = latest_checkpoint(tmp_path)
    assert latest == tmp_path / checkpoint_name(2000)
    assert load_checkpoint(latest)[1]["step"] == 2000

    removed = prune_checkpoints(tmp_path, keep=2)
    assert sorted(p.name for p in removed) == [checkpoint_name(5), checkpoint_name(30)]
    remaining = sorted(p.name for p in tmp_path.glob("ckpt_*.h5"))
    assert remaining == [checkpoint_name(100), checkpoint_name(2000), "ckpt_notes.h5"]
    assert prune_checkpoints(tmp_path, keep=5) == []
    with pytest.raises(ValueError):
        prune_checkpoints(tmp_path, keep=-1)


def test_read_vtu_round_trip(tmp_path):
    from wcmps.output.vtk import read_vtu, write_vtu

    rng = np.random.default_rng(3)
    x = rng.random((17, 2))
    data = {"p": rng.random(17), "kind": rng.integers(0, 3, 17).astype(np.uint8),
            "u": rng.random((17, 2))}
    write_vtu(tmp_path / "a.vtu", x, data, time=0.25)
    pts, got, t = read_vtu(tmp_path / "a.vtu")
    assert t == 0.25
    np.testing.assert_array_equal(pts[:, :2], x)
    np.testing.assert_array_equal(got["p"], data["p"])
    np.testing.assert_array_equal(got["kind"], data["kind"])
    np.testing.assert_array_equal(got["u"][:, :2], data["u"])


def test_front_probe_skips_grains_apart_from_the_body():
    """The dry column of V5 with a clump of 2 x 2 grains on the floor 4 l0 ahead of it: the
    wall particles and each other give the lower two more than n0/2 (what the front used to
    ask: it put the front at the clump, 0.125 m), and the front is still the column's edge,
    x = 0.1 m."""
    from conftest import CASES
    from wcmps.case.loader import load_case
    from wcmps.model import Model
    from wcmps.output.probes import Probes
    from wcmps.particles import FLUID

    grains = "{min=[0.115,0.0],max=[0.125,0.01],phase='sediment'}"
    column = "{min=[0.0,0.0],max=[0.1,0.1],phase='sediment'}"
    m = Model(load_case(CASES / "granular_collapse.toml", [f"fluid=[{column},{grains}]"]))
    f = m.particles.kind == FLUID
    clump = m.particles.x[f, 0] > 0.11
    assert clump.sum() == 4 and (m.particles.nd[f][clump] > 0.5 * m.n0).any()
    assert Probes(m).front_x() == pytest.approx(0.1, abs=1e-9)
