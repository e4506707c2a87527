"""Fuzzed case files: every mutation of every shipped case is either accepted (exit 0) or
refused with one line (exit 2); none raises, hangs or allocates what it will not use.

The mutations are drawn with a fixed seed, so a failure names a mutation that can be made
again. Each runs in-process through ``wcmps info``; the machine's memory is taken as at most
24 GiB, so that what the size check refuses does not depend on the machine.
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
import random
import resource
import signal
import time
import tomllib
import warnings

import pytest
import tomli_w

from conftest import CASES

SEED = 1234
SECONDS_PER_FILE = 10.0
MAX_RSS_GROWTH = 1.5 * 2**30
REFUSED = {2}
EITHER = {0, 2}

NON_FINITE = [math.nan, math.inf, -math.inf]
EXTREME = [1e300, -1e300, 1e-300, 1e30, -1e30, 1e-30, 0, -1, 2**62]
NOT_NUMBERS = [True, False, "1.0", [1.0], {"a": 1.0}]


def _leaves(node, path=()):
    """(path, value) of every scalar and every list of numbers in a parsed case."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(node, list) and node and all(isinstance(v, (dict, list)) for v in node):
        for k, v in enumerate(node):
            yield from _leaves(v, path + (k,))
    else:
        yield path, node
        if isinstance(node, list):
            for k, v in enumerate(node):
                yield path + (k,), v


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _set(data, path, value):
    out = copy.deepcopy(data)
    data_at(out, path[:-1])[path[-1]] = value
    return out


def data_at(data, path):
    for k in path:
        data = data[k]
    return data


def _name(path) -> str:
    return ".".join(str(k) for k in path)


def _dumps(data) -> bytes:
    return tomli_w.dumps(data).encode()


def mutations(case_file):
    """(label, file bytes, exit codes allowed) for one shipped case."""
    rng = random.Random(f"{SEED}:{case_file.name}")
    text = case_file.read_bytes()
    data = tomllib.loads(text.decode())
    dim = len(data["domain"]["min"])
    l0 = data["particles"]["l0"]
    leaves = list(_leaves(data))
    numbers = [(p, v) for p, v in leaves if _number(v)]
    vectors = [(p, v) for p, v in leaves if isinstance(v, list) and v and all(map(_number, v))]
    flags = [(p, v) for p, v in leaves if isinstance(v, bool)]
    words = [(p, v) for p, v in leaves if isinstance(v, str)]
    boxes = [p for p, v in leaves if p and p[-1] == "min"]

    def pick(pool, k):
        return rng.sample(pool, min(k, len(pool)))

    def edit(label, path, value, allowed):
        return (f"{label}: {_name(path)} = {value!r}"[:160], _dumps(_set(data, path, value)),
                allowed)

    # non-finite numbers, anywhere a number goes (an unbounded pressure clip is the one
    # place inf means something)
    for p, _ in pick(numbers, 8):
        for v in NON_FINITE:
            yield edit("non-finite", p, v, EITHER if p[-1] == "p_max" and v > 0 else REFUSED)
    # huge and tiny numbers: refused, or harmless
    for p, _ in pick(numbers, 3):
        for v in rng.sample(EXTREME, 3):
            yield edit("extreme", p, v, EITHER)
    # wrong types: booleans, strings, arrays and tables for numbers; numbers for the rest
    for p, _ in pick(numbers, 6):
        yield edit("type", p, rng.choice(NOT_NUMBERS), REFUSED)
    for p, v in pick(flags + words, 4):
        yield edit("type", p, 1, REFUSED)
    for p, v in pick(vectors, 2):
        yield edit("type", p, [str(x) for x in v], REFUSED)
    # swapped min and max (walls and fills then vanish), or one axis of them
    for p in boxes:
        parent = _set(data, p, data_at(data, p[:-1])["max"])
        swapped = _set(parent, p[:-1] + ("max",), data_at(data, p))
        yield f"swapped: {_name(p[:-1])}", _dumps(swapped), REFUSED
        a = rng.randrange(dim)
        lo, hi = list(data_at(data, p)), list(data_at(data, p[:-1])["max"])
        lo[a], hi[a] = hi[a], lo[a]
        one = _set(_set(data, p, lo), p[:-1] + ("max",), hi)
        yield f"swapped axis {a}: {_name(p[:-1])}", _dumps(one), REFUSED
    # walls over the whole fluid, and no fluid at all
    covered = copy.deepcopy(data)
    for f in [f for f in data["fluid"] if "min" in f]:  # the boxes
        covered.setdefault("walls", []).append(
            {"type": "box", "min": [a - l0 for a in f["min"]], "max": [b + l0 for b in f["max"]]})
    yield "walls over all the fluid", _dumps(covered), REFUSED
    yield "no fluid", _dumps(_set(data, ("fluid",), [])), REFUSED
    # degenerate polygons and polylines
    lo, hi = data["fluid"][0]["min"], data["fluid"][0]["max"]
    for verts in ([], [lo[:2]], [lo[:2], hi[:2]], [lo[:2], hi[:2], hi[:2]],
                  [lo[:2], [(a + b) / 2 for a, b in zip(lo[:2], hi[:2])], hi[:2]]):
        poly = _set(data, ("fluid", 0), {"shape": "polygon", "vertices": verts})
        yield f"polygon of {len(verts)} vertices", _dumps(poly), REFUSED
    for pts in ([lo[:2]], [lo[:2], lo[:2]], [lo[:2], hi[:2], hi[:2]]):
        line = _set(data, ("walls",), data.get("walls", []) + [{"type": "polyline", "points": pts}])
        yield f"polyline of {pts}", _dumps(line), REFUSED
    # vectors of the wrong length
    for p, v in pick(vectors, 5):
        yield edit("short vector", p, v[:-1], REFUSED)
        yield edit("long vector", p, v + [0.0], REFUSED)
    probe = {"name": "p", "position": [0.0] * (dim + 1)}
    out = data.get("output", {})
    yield ("probe of dim + 1 components",
           _dumps(_set(data, ("output",), {**out, "pressure_probes": [probe]})), REFUSED)
    moving = _set(data, ("fluid", 0, "velocity"), [0.0] * (5 - dim))
    yield "fill velocity of the wrong length", _dumps(moving), REFUSED
    # absurd sizes and run lengths (the size check), with and without the opt-in
    for factor in (1e-4, 3e-5 / l0, 1e-300 / l0):
        yield edit("memory", ("particles", "l0"), l0 * factor, REFUSED)
    yield ("memory, allowed", _dumps(_set(_set(data, ("particles", "l0"), l0 * 1e-6),
                                          ("numerics",), {**data.get("numerics", {}),
                                                          "allow_large": True})), REFUSED)
    for p, v in (("time", "end"), data["time"]["end"] * 1e6), (("time", "end"), 1e300), \
                 (("physics", "c0"), 1e12), (("time", "dt_max"), 1e-12):
        yield edit("steps", p, v, REFUSED)
    for far in (1e9, 1e12):
        yield edit("domain", ("domain", "max"), [far] * dim, REFUSED)
        yield edit("domain", ("domain", "min"), [-far] * dim, REFUSED)
    # text-level damage: random bytes, invalid UTF-8, a BOM, deep nesting, truncation
    for n in (1, 16, 200, 4000):
        yield f"random bytes ({n})", rng.randbytes(n), REFUSED
    for bad in (b"\xff", b"\xc3\x28", b"\xed\xa0\x80", b"\xf0\x28\x8c\x28"):
        at = text.index(b"#") + 1 if b"#" in text else 0
        yield f"invalid UTF-8 {bad!r} in a comment", text[:at] + bad + text[at:], REFUSED
        at = rng.randrange(len(text))
        yield f"invalid UTF-8 {bad!r} at {at}", text[:at] + bad + text[at:], REFUSED
    yield "BOM", b"\xef\xbb\xbf" + text, {0}
    for depth in (50, 5000):
        yield f"{depth}-deep array", b"x = " + b"[" * depth + b"]" * depth + b"\n" + text, REFUSED
        yield (f"{depth}-deep table", b"x = " + b"{a = " * depth + b"1" + b"}" * depth + b"\n"
               + text, REFUSED)
        nested = text.replace(b"[domain]\n", b"[domain]\nperiodic = " + b"[" * depth
                              + b"]" * depth + b"\n", 1)
        yield f"{depth}-deep domain.periodic", nested, REFUSED
    lines = text.splitlines(keepends=True)
    for _ in range(2):
        k = rng.randrange(len(lines))
        yield f"line {k + 1} deleted", b"".join(lines[:k] + lines[k + 1:]), EITHER
        yield f"line {k + 1} doubled", b"".join(lines[:k + 1] + lines[k:]), EITHER
        cut = rng.randrange(len(text))
        yield f"truncated at byte {cut}", text[:cut], EITHER


class _Timeout(Exception):
    pass


def _info(path) -> tuple[int, str, str]:
    """Exit code, stdout and stderr of ``wcmps info``; a warning (which the command line
    would print) is written to stderr as well."""
    from wcmps.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = main(["info", str(path)])
    return code, out.getvalue(), err.getvalue() + "".join(f"{w.message}\n" for w in caught)


def _on_alarm(signum, frame):
    raise _Timeout()


def test_fuzzed_cases_exit_cleanly(tmp_path, monkeypatch):
    from wcmps.case import geometry
    from wcmps.case.loader import load_case

    real = geometry.total_memory
    monkeypatch.setattr(geometry, "total_memory", lambda: min(real(), 24.0 * 2**30))
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    failures, codes, slowest = [], {0: 0, 2: 0}, (0.0, "")
    count = 0
    previous = signal.signal(signal.SIGALRM, _on_alarm)
    try:
        for case_file in sorted(CASES.glob("*.toml")):
            # untimed, once: the kernels the case needs are compiled here, not in a mutation
            # (a cold cache is not a hang)
            assert _info(case_file)[0] == 0, case_file
            for k, (label, content, allowed) in enumerate(mutations(case_file)):
                count += 1
                name = f"{case_file.name} #{k} {label}"
                path = tmp_path / f"{case_file.stem}_{k}.toml"
                path.write_bytes(content)
                t0 = time.perf_counter()
                signal.setitimer(signal.ITIMER_REAL, SECONDS_PER_FILE)
                try:
                    code, out, err = _info(path)
                except BaseException as e:  # anything but a clean exit code is a failure
                    signal.setitimer(signal.ITIMER_REAL, 0)
                    if isinstance(e, KeyboardInterrupt):
                        raise
                    what = "timed out" if isinstance(e, _Timeout) else f"raised {e!r}"[:300]
                    failures.append(f"{name}: {what}")
                    continue
                signal.setitimer(signal.ITIMER_REAL, 0)
                dt = time.perf_counter() - t0
                slowest = max(slowest, (dt, name))
                codes[code] = codes.get(code, 0) + 1
                lines = err.strip().splitlines()
                if code not in allowed:
                    failures.append(f"{name}: exit {code}, expected {sorted(allowed)}: {err.strip()}")
                elif code == 0 and err:
                    failures.append(f"{name}: accepted, but wrote to stderr: {err!r}")
                elif code == 2 and (len(lines) != 1 or str(path) not in lines[0]
                                    and "--set" not in lines[0]):
                    failures.append(f"{name}: expected one line naming the file, got {err!r}")
                elif label == "BOM" and load_case(path) != load_case(case_file):
                    failures.append(f"{name}: read otherwise than the case without the BOM")
                elif label.startswith(("memory:", "steps")) and not (
                        "GiB" in err or "steps" in err or " l0 " in err):
                    failures.append(f"{name}: the refusal does not say what it would need: {err}")
                path.unlink()
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - rss0
    print(f"{count} mutations, exit codes {codes}, slowest {slowest[0]:.2f} s ({slowest[1]}), "
          f"peak RSS grew {grown / 2**20:.0f} MiB")
    assert count >= 500
    assert not failures, f"{len(failures)} of {count} mutations:\n" + "\n".join(failures[:40])
    assert grown < MAX_RSS_GROWTH, f"peak RSS grew by {grown / 2**30:.2f} GiB"


@pytest.mark.parametrize("case_file", sorted(CASES.glob("*.toml")), ids=lambda p: p.stem)
def test_every_mutation_class_is_drawn(case_file):
    labels = {label.split(":")[0].split(" (")[0] for label, _, _ in mutations(case_file)}
    for needed in ("non-finite", "extreme", "type", "walls over all the fluid", "no fluid",
                   "polygon of 2 vertices", "short vector", "long vector", "memory", "steps",
                   "domain", "random bytes", "BOM", "5000-deep array", "probe of dim + 1 components"):
        assert any(lab.startswith(needed) for lab in labels), needed
    assert any(lab.startswith("swapped") for lab in labels)
    assert any(lab.startswith("invalid UTF-8") for lab in labels)


GOOD = (CASES / "koshizuka_oka.toml").read_bytes()


@pytest.mark.parametrize("content,args,needle", [
    (random.Random(SEED).randbytes(300), [], "expected UTF-8 text"),
    (GOOD.replace(b"[0.0, -9.81]", b"[0.0, nan]"), [], "key 'physics.gravity[1]'"),
    (GOOD.replace(b"position = [0.0, 0.005]", b"position = [0.1, 0.1, 0.1, 0.1]"), [],
     "2 components"),
    (GOOD, ["--set", "particles.l0=1e-6"], "expected a case that fits in memory"),
    (GOOD, ["--set", "time.end=abc"], "--set time.end=abc: key 'time.end'"),
], ids=["random-bytes", "nan", "probe-components", "memory", "bad-set"])
def test_run_refuses_bad_input_in_a_subprocess(tmp_path, content, args, needle):
    import subprocess
    import sys

    bad = tmp_path / "bad.toml"
    bad.write_bytes(content)
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("earlier run")
    r = subprocess.run([sys.executable, "-m", "wcmps", "run", str(bad), "-o", str(out), *args],
                       capture_output=True, text=True, timeout=300)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert lines[0].startswith("wcmps: error: ") and needle in lines[0], lines[0]
    assert r.stdout == ""
    assert [p.name for p in out.iterdir()] == ["summary.json"]
    assert (out / "summary.json").read_text() == "earlier run"
