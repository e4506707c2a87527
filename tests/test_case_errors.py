"""Bad input: one clear line naming file, key and expectation; exit 2; OUT untouched."""

import pytest

from conftest import CASES, run_cli

GOOD = (CASES / "koshizuka_oka.toml").read_text()
GATE = (CASES / "koshizuka_oka_gate.toml").read_text()


@pytest.mark.parametrize("edit,needle", [
    (lambda s: s.replace("[physics]", "[physics"), "TOML syntax error"),
    (lambda s: s.replace("c0 = 35.0", "c00 = 35.0"), "key 'physics.c00': unknown key (did you mean 'c0'?)"),
    (lambda s: s.replace("l0 = 0.0073", 'l0 = "fine"'), "key 'particles.l0'"),
    (lambda s: s.replace("l0 = 0.0073", "l0 = -0.01"), "key 'particles.l0': expected: input should be greater than 0"),
    (lambda s: s.replace("max = [0.146, 0.292]", "max = [0.146, 2.0]"), "key 'fluid[0]': expected particles inside the domain"),
    (lambda s: s.replace("c0 = 35.0", 'c0 = 35.0\nwall_law = "rough"'), "key 'physics.wall_roughness': expected: the roughness k_s"),
    (lambda s: GATE.replace("acceleration = 10.0", "acceleration = 100.0").replace("[0.0, 3.0]", "[0.0, 6.0]"),
     "key 'walls[1].motion': expected the wall to stay inside the domain"),
    (lambda s: GATE.replace("[0.0, 3.0]", "[0.0, 0.0]"), "key 'walls[1].motion': velocity must not be zero"),
    (lambda s: GATE.replace("min = [0.146, 0.0]", "min = [0.146, -0.02]"),
     "key 'walls[1].motion': expected a moving wall clear of the others; it lies inside walls[0]"),
    # non-finite numbers, booleans for numbers and numbers for booleans
    (lambda s: s.replace("[0.0, -9.81]", "[0.0, nan]"), "key 'physics.gravity[1]': expected: input should be a finite number"),
    (lambda s: s.replace("end = 0.30", "end = inf"), "key 'time.end': expected: input should be a finite number"),
    (lambda s: s.replace("end = 0.30", "end = true"), "key 'time.end': expected: input should be a valid number, got True"),
    (lambda s: s.replace("density = 1000.0", "density = -inf"), "key 'materials.water.density': expected: input should be a finite number"),
    (lambda s: s.replace("front = true", "front = 1"), "key 'output.front': expected: input should be a valid boolean, got 1"),
    # walls that vanish or cover all the fluid, no fluid, degenerate polygons
    (lambda s: s.replace("min = [0.0, 0.0]\nmax = [0.584, 0.584]", "min = [0.584, 0.584]\nmax = [0.0, 0.0]"),
     "key 'walls[0].max': expected max > min along every axis"),
    (lambda s: s + '[[walls]]\ntype = "box"\nmin = [-0.01, -0.01]\nmax = [0.2, 0.3]\n',
     "key 'fluid[0]': expected fluid outside the walls; all of it lies inside walls[1]"),
    (lambda s: s.replace("[[fluid]]\nmin = [0.0, 0.0]\nmax = [0.146, 0.292]", ""), "key 'fluid': expected at least one fluid region"),
    (lambda s: s.replace("[[fluid]]\nmin = [0.0, 0.0]\nmax = [0.146, 0.292]",
                         '[[fluid]]\nshape = "polygon"\nvertices = [[0.0, 0.0], [0.146, 0.292]]'),
     "key 'fluid[0].vertices': expected: list should have at least 3 items"),
    (lambda s: s.replace("[[fluid]]\nmin = [0.0, 0.0]\nmax = [0.146, 0.292]",
                         '[[fluid]]\nshape = "polygon"\nvertices = [[0.0, 0.0], [0.073, 0.146], [0.146, 0.292]]'),
     "key 'fluid[0].vertices': expected a polygon that encloses an area"),
    (lambda s: GATE.replace("min = [0.146, 0.0]\nmax = [0.1752, 0.45]", "min = [0.1752, 0.45]\nmax = [0.146, 0.0]"),
     "key 'walls[1].max': expected max > min"),
    # vectors of the wrong length, a domain absurdly large for l0
    (lambda s: s.replace("position = [0.0, 0.005]", "position = [0.0, 0.1, 0.0, 0.0]"),
     "key 'output.pressure_probes[0].position': expected 2 components (the domain's), got 4"),
    (lambda s: s.replace("max = [0.7, 1.5]", "max = [1e12, 1.5]"), "key 'domain.max': expected coordinates within 1e+08 l0"),
    # the size check: memory and steps, before anything is allocated
    (lambda s: s.replace("l0 = 0.0073", "l0 = 1e-6"), "expected a case that fits in memory: about"),
    (lambda s: s.replace("end = 0.30", "end = 1e10"), "key 'time.end': expected at most 1e+08 steps: about"),
    # a control character in a key stays on the one line
    (lambda s: s.replace("c0 = 35.0", 'c0 = 35.0\n"a\\nb" = 1'), "key 'physics.a\\nb': unknown key"),
])
def test_bad_case_is_one_clear_line(tmp_path, capsys, edit, needle):
    bad = tmp_path / "bad.toml"
    bad.write_text(edit(GOOD))
    out = tmp_path / "out"
    out.mkdir()
    earlier = out / "summary.json"
    earlier.write_text("earlier run")
    code = run_cli("run", bad, "-o", out)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert str(bad) in err and needle in err, err
    assert "Traceback" not in err
    assert earlier.read_text() == "earlier run"
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]


def test_missing_key_and_bad_override(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace("c0 = 35.0", ""))
    assert run_cli("info", bad) == 2
    assert "key 'physics.c0': required key is missing" in capsys.readouterr().err
    assert run_cli("info", CASES / "koshizuka_oka.toml", "--set", "time.cfl=3") == 2
    assert "key 'time.cfl'" in capsys.readouterr().err


def test_run_refuses_to_overwrite_a_run(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "case.resolved.toml").write_text("x")
    assert run_cli("run", CASES / "koshizuka_oka.toml", "-o", out) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert (out / "case.resolved.toml").read_text() == "x"


def test_overwrite_replaces_every_file_of_the_earlier_run(tmp_path):
    """Nothing of the earlier run survives to be read as the new one's (a metrics.json of
    its validation, its plots, a later checkpoint); a file of the user's stays."""
    out = tmp_path / "out"
    short = ("--set", "particles.l0=0.02", "--set", "time.max_steps=3", "-q")
    assert run_cli("run", CASES / "koshizuka_oka.toml", "-o", out, *short) == 0
    stale = ("metrics.json", "report.md", "profiles.csv", "compare_free_surface.png",
             "checkpoints/ckpt_999999999.h5", "vtk/stale.vtu")
    for f in stale:
        (out / f).parent.mkdir(exist_ok=True)
        (out / f).write_text("earlier")
    (out / "notes.txt").write_text("mine")
    assert run_cli("run", CASES / "koshizuka_oka.toml", "-o", out, "--overwrite", *short) == 0
    assert [f for f in stale if (out / f).exists()] == []
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "summary.json").exists() and (out / "case.resolved.toml").exists()


def test_case_from_python_equals_file():
    import tomllib

    from wcmps import Case, load_case

    a = load_case(CASES / "koshizuka_oka.toml")
    b = Case.model_validate(tomllib.loads(GOOD))
    assert a == b
    assert a.particles.re_over_l0 == 4.0 and a.particles.boundary_layers == 4


def test_case_reference_doc_is_current():
    from wcmps.case.reference import markdown

    doc = (CASES.parent / "docs" / "case-reference.md").read_text()
    assert doc.strip() == markdown().strip(), "regenerate: python -m wcmps.case.reference > docs/case-reference.md"


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


L0_LINE = 1 + next(k for k, line in enumerate(GOOD.splitlines()) if "# L / 20" in line)


@pytest.mark.parametrize("content,needle", [
    (b"\xef\xbb\xbf" + GOOD.encode(), None),  # a byte-order mark is accepted
    (GOOD.encode().replace(b"# L / 20", b"# L / 20 \xff\xfe"),
     f"expected UTF-8 text; byte 0xff on line {L0_LINE} is not"),
    (bytes(range(256)) * 4, "expected UTF-8 text"),
    (b"\x00\x01\x02garbage = [", "TOML syntax error"),
    (b"x = " + b"[" * 5000 + b"]" * 5000 + b"\n" + GOOD.encode(), "nested too deeply"),
], ids=["bom", "invalid-utf8-in-comment", "random-bytes", "control-bytes", "deep-nesting"])
def test_file_bytes(tmp_path, capsys, content, needle):
    path = tmp_path / "case.toml"
    path.write_bytes(content)
    code = run_cli("info", path)
    if needle is None:
        assert code == 0
        with_bom = capsys.readouterr().out
        assert run_cli("info", CASES / "koshizuka_oka.toml") == 0
        assert with_bom == capsys.readouterr().out
        return
    assert code == 2
    err = _one_line_error(capsys)
    assert str(path) in err and needle in err, err


@pytest.mark.parametrize("threads", ["-1", "0", "two"])
def test_threads_must_be_positive(tmp_path, capsys, threads):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as e:
        run_cli("run", CASES / "koshizuka_oka.toml", "-o", out, "--threads", threads)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1  # no usage lines before it
    assert f"argument --threads: expected a positive integer, got '{threads}'" in err[0]
    assert not out.exists()


def test_output_must_be_a_writable_folder(tmp_path, capsys, monkeypatch):
    import os

    file = tmp_path / "file"
    file.write_text("mine")
    for out, needle in ((file, "expected a folder for the output; this is a file"),
                        (file / "out", f"cannot make the output folder: {file} is a file")):
        assert run_cli("run", CASES / "koshizuka_oka.toml", "-o", out) == 2
        err = _one_line_error(capsys)
        assert err.startswith(f"wcmps: error: {out}: ") and needle in err, err
    assert file.read_text() == "mine"
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    if os.access(locked, os.W_OK):  # root: the permission bits do not bind, say they do
        real = os.access
        monkeypatch.setattr(os, "access", lambda p, mode, **kw: False if p == locked
                            else real(p, mode, **kw))
    assert run_cli("run", CASES / "koshizuka_oka.toml", "-o", locked / "out") == 2
    assert f"{locked} is not writable" in _one_line_error(capsys)
    assert not (locked / "out").exists()


def test_bad_override_names_the_override(tmp_path, capsys):
    case = CASES / "koshizuka_oka.toml"
    out = tmp_path / "out"
    assert run_cli("run", case, "-o", out, "--set", "time.end=abc") == 2
    err = _one_line_error(capsys)
    assert err == ("wcmps: error: --set time.end=abc: key 'time.end': expected: input should be "
                   "a valid number, got 'abc'"), err
    assert not out.exists()
    # an error in the file itself still names the file, with overrides present
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace("end = 0.30", "end = true"))
    assert run_cli("info", bad, "--set", "time.cfl=0.1") == 2
    assert f"{bad}: key 'time.end'" in _one_line_error(capsys)
    assert run_cli("info", case, "--set", "walls.0.min=[0.0, nan]") == 2
    assert "--set walls.0.min=[0.0, nan]: key 'walls[0].min[1]'" in _one_line_error(capsys)


def test_size_check_against_the_machine_and_allow_large(monkeypatch, capsys):
    import json

    from wcmps.case import geometry
    from wcmps.case.loader import load_case
    from wcmps.case.schema import MEMORY_SHARE

    case = CASES / "koshizuka_oka.toml"
    finer = ["--set", "particles.l0=0.00365"]
    need = geometry.estimate(load_case(case, finer[1:])).bytes
    monkeypatch.setattr(geometry, "total_memory", lambda: 0.99 * need / MEMORY_SHARE)
    assert run_cli("info", case, *finer) == 2
    err = _one_line_error(capsys)
    assert f"need about {need / 2**30:.3g} GiB" in err and "--allow-large" in err, err
    assert run_cli("info", case, *finer, "--allow-large") == 0
    assert json.loads(capsys.readouterr().out)["total"] > 0
    monkeypatch.setattr(geometry, "total_memory", lambda: 1.01 * need / MEMORY_SHARE)
    assert run_cli("info", case, *finer) == 0
    capsys.readouterr()
    # steps: refused past the limit, capped by max_steps, or allowed
    long = ["--set", "time.end=1e5"]
    assert run_cli("info", case, *long) == 2
    assert "key 'time.end': expected at most 1e+08 steps" in _one_line_error(capsys)
    assert run_cli("info", case, *long, "--set", "time.max_steps=100") == 0
    capsys.readouterr()
    assert run_cli("info", case, *long, "--allow-large") == 0
    assert json.loads(capsys.readouterr().out)["steps_estimate"] > 1e8
    # past what can be indexed, no flag helps
    assert run_cli("info", case, "--set", "particles.l0=1e-6", "--allow-large") == 2
    assert "expected fewer than 2^32 particles" in _one_line_error(capsys)


@pytest.mark.parametrize("name", ["koshizuka_oka", "hydrostatic_3d", "static_bed",
                                  "poiseuille_bingham"])
def test_size_estimate_against_the_model(name):
    from wcmps.case.geometry import estimate
    from wcmps.case.loader import load_case
    from wcmps.model import Model

    case = load_case(CASES / f"{name}.toml")
    s = estimate(case)
    m = Model(case)
    n = m.particles.n
    assert 0.7 * n < s.particles < 1.5 * n  # fills cut by walls and later fills count once
    assert s.bytes > m.bytes_per_particle() * n  # a peak: at least what the model holds
    assert s.dt == pytest.approx(m.dt, rel=1e-9) and s.dt_limit == m.dt_limit
