"""``wcmps sweep``: the runs of a study on a Dask cluster, one table of their results.

Each run is a folder ``DIR/runs/<name>`` written as ``wcmps run`` writes one, plus
``study_run.json`` (what to run) and ``result.json`` (how it ended). Re-running the same
study skips the runs that completed, goes on from its newest checkpoint with a run that was
interrupted, and starts again a run that failed; ``results.csv`` is rewritten after every
run that ends, so a study killed at any moment leaves the table of what had finished.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import re
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..errors import CaseError
from ..output.atomic import atomic_write_text
from . import plan, runner, table

log = logging.getLogger("wcmps")
# seconds between progress lines while no run ends
PROGRESS_S = 30.0


@dataclass
class Run:
    name: str
    params: dict[str, str]   # the swept keys' values (TOML texts)
    folder: Path
    result: dict | None = None


@dataclass
class Study:
    """What a sweep needs, checked before anything runs."""

    case: Path
    out: Path
    keys: list[str]
    runs: list[Run]
    overrides: list[str] = field(default_factory=list)  # --set, before each run's own
    measured: Path | None = None
    validation: str | None = None
    threads_per_run: int = 1
    case_sha256: str = ""               # the files' digests when the study was planned
    measured_sha256: str | None = None


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def validation_of(case) -> str | None:
    """The shipped validation named like the case, whose metrics each run reports."""
    from ..validation.registry import CASES

    return case.case.name if case.case.name in CASES else None


def _check_case(case_file: Path, overrides: list[str], grid_texts: list[str],
                option: str = "--grid"):
    """The case with these overrides, or a CaseError that names the --grid value at fault."""
    from ..case.geometry import check_size
    from ..case.loader import load_case

    try:
        case = load_case(case_file, overrides)
        check_size(case, str(case_file))
        return case
    except CaseError as e:
        for text in grid_texts:
            if e.file == f"--set {text}" or (e.file == "--set" and e.key == text):
                raise CaseError(f"{option} {text}", e.key, e.expected) from None
        raise


def _check_measured(measured: Path, case, file: str) -> None:
    from ..analysis.profiles import read_profiles_csv

    times = sorted({t for t, _ in read_profiles_csv(measured)})
    if not case.output.vtk_interval:
        raise CaseError(file, "output.vtk_interval", "expected snapshots to take the profiles "
                        "compared with --measured from; set output.vtk_interval")
    late = [t for t in times if t > case.time.end + 1e-9]
    if late:
        raise CaseError(str(measured), None, f"measured profiles at t = {late[0]:g} s, after "
                        f"the run's end (time.end = {case.time.end:g} s)")


def plan_study(case_file, out, points: list[dict[str, str]], keys: list[str],
               overrides: list[str] = (), measured=None, threads_per_run: int = 1,
               names: list[str] | None = None, option: str = "--grid") -> Study:
    """Checks every run's case (a bad key or value is a CaseError before anything runs)
    and that DIR's runs, if any, are runs of this study."""
    case_file, out = Path(case_file).resolve(), Path(out)
    if not case_file.is_file():
        raise CaseError(str(case_file), None, "not found: expected a case file (.toml)")
    from ..output.folder import check_output

    check_output(out)
    measured = Path(measured).resolve() if measured else None
    names = names or plan.run_names(points)
    sha = _sha256(case_file)
    measured_sha = _sha256(measured) if measured else None
    runs, validation = [], None
    for name, p in zip(names, points):
        texts = [f"{k}={v}" for k, v in p.items()]
        case = _check_case(case_file, list(overrides) + texts, texts, option)
        validation = validation_of(case)
        if measured:
            _check_measured(measured, case, str(case_file))
        folder = out / "runs" / name
        spec = folder / runner.SPEC
        if spec.exists():
            old = json.loads(spec.read_text())
            if (old.get("case_sha256") != sha or old.get("overrides") != list(overrides) + texts
                    or old.get("measured_sha256") != measured_sha):
                raise CaseError(str(folder), None, "holds a run of another case, other "
                                "overrides or another --measured file: give the study "
                                "another -o DIR")
        runs.append(Run(name, p, folder, runner.read_result(folder)))
    return Study(case_file, out, list(keys), runs, list(overrides), measured, validation,
                 threads_per_run, sha, measured_sha)


def _write_spec(study: Study, r: Run) -> None:
    r.folder.mkdir(parents=True, exist_ok=True)
    spec = {"case": str(study.case), "case_sha256": study.case_sha256,
            "overrides": study.overrides + [f"{k}={v}" for k, v in r.params.items()],
            "params": r.params, "validation": study.validation,
            "measured": str(study.measured) if study.measured else None,
            "measured_sha256": study.measured_sha256,
            "threads": study.threads_per_run}
    atomic_write_text(r.folder / runner.SPEC, json.dumps(spec, indent=2) + "\n")


def _cost(r: Run) -> float:
    """Priority: finer runs first (they take longest; the short ones fill in at the end)."""
    l0 = table.number(r.params.get("particles.l0"))
    return -math.log(l0) if l0 else 0.0


def _ignore_sigint() -> None:
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


class Client:
    """A Dask client on ``scheduler`` (an address), or on a LocalCluster of ``workers``
    processes with one task each, made for the study and closed after it."""

    def __init__(self, scheduler: str | None, workers: int, threads_per_run: int = 1):
        import dask
        from distributed import Client as DaskClient, LocalCluster

        self.cluster = None
        if scheduler:
            try:
                self.client = DaskClient(scheduler, timeout="30s")
            except (OSError, TimeoutError, ValueError) as e:
                raise CaseError("--scheduler", None, f"cannot reach the Dask scheduler at "
                                f"{scheduler!r} ({type(e).__name__}: {e})") from None
        else:
            # Numba's pool sized to the run: idle OpenMP threads spin, and with two runs on
            # two cores that made each 1.23x slower (docs/studies.md). No memory limit of
            # Dask's: each run's case passed the size check, which refuses what would not fit.
            # Dask's sampling profiler off: it walks the run's stack every 10 ms.
            with dask.config.set({"distributed.worker.profile.enabled": False}):
                self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                            processes=True, dashboard_address=None,
                                            silence_logs=logging.ERROR, memory_limit=0,
                                            env={"NUMBA_NUM_THREADS": str(threads_per_run)})
            self.client = DaskClient(self.cluster)
            # Ctrl-C reaches every process of the group: this one closes the cluster, and the
            # workers it ends should not each print a traceback of their own
            self.client.run(_ignore_sigint)

    def close(self) -> None:
        try:
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()


def default_workers(threads_per_run: int) -> int:
    return max(1, (os.cpu_count() or 1) // max(1, threads_per_run))


_RUN_ETA = re.compile(r"\(([\d.]+) %\).*ETA (-?[\d.]+) s")


def _run_eta(folder: Path, since: float) -> float | None:
    """The ETA a run under way last logged (its progress lines in run.log), if any."""
    log_file = folder / "run.log"
    try:
        if log_file.stat().st_mtime < since:
            return None
        with open(log_file, "rb") as fh:
            fh.seek(max(0, fh.seek(0, 2) - 4096))
            tail = fh.read().decode(errors="replace")
    except OSError:
        return None
    hits = _RUN_ETA.findall(tail)
    return max(0.0, float(hits[-1][1])) if hits else None


def _eta(runs: list[Run], done_times: list[float], workers: int, since: float) -> str:
    """The longest ETA of the runs under way (as they last logged it; the mean duration of
    the runs done where none is logged yet), then the waiting ones at that mean duration,
    ``workers`` at a time."""
    left = [r for r in runs if r.result is None]
    mean = sum(done_times) / len(done_times) if done_times else None
    etas = [e for e in (_run_eta(r.folder, since) for r in left) if e is not None]
    unknown = min(len(left), workers) - len(etas)
    if not left or (unknown > 0 and mean is None):
        return ""
    going = max(etas + [mean] * max(0, unknown))
    if len(left) > workers and mean is None:  # no run done yet to time the waiting ones by
        return f", the runs under way done in {_duration(going)}"
    s = going + (mean or 0.0) * math.ceil(max(0, len(left) - workers) / max(1, workers))
    return f", ETA {_duration(s)}"


def _duration(s: float) -> str:
    return f"{int(s // 60)} min {int(s % 60)} s" if s >= 60 else f"{s:.0f} s"


def tabulate(study: Study, plots: bool = True) -> list[dict]:
    """The table of the runs as they stand: ``results.csv`` and (``plots``) ``plots/``."""
    t = [table.row(r.name, r.params, r.result) for r in study.runs]
    atomic_write_text(study.out / "results.csv", table.to_csv(t, study.keys))
    if plots:
        table.plot(t, study.keys, study.out / "plots")
    return t


def execute(study: Study, scheduler: str | None = None, workers: int | None = None,
            progress: Callable[[str], None] | None = None, client=None,
            plots: bool = True, rerun_failed: bool = True, lock: bool = True) -> list[dict]:
    """Runs what is not done yet (``rerun_failed``: the runs that failed too); returns the
    table (one dict per run, in the study's order) and writes ``results.csv``. ``client``:
    an existing Dask client (e.g. on a dask-jobqueue cluster), used as it is. ``lock``:
    take DIR's lock (False: the caller holds it)."""
    import contextlib

    from distributed import wait

    from ..output.lock import FolderLock

    say = progress or (lambda s: print(s, file=sys.stderr, flush=True))
    study.out.mkdir(parents=True, exist_ok=True)
    todo = [r for r in study.runs
            if r.result is None or (rerun_failed and r.result.get("status") != "completed")]
    rows = {r.name: r for r in study.runs}

    def write_table() -> list[dict]:
        return tabulate(study, plots=False)

    with FolderLock(study.out) if lock else contextlib.nullcontext():
        skipped = len(study.runs) - len(todo)
        say(f"study: {len(study.runs)} runs, {skipped} already completed, {len(todo)} to run")
        if todo:
            workers = workers or min(len(todo), default_workers(study.threads_per_run))
            # the cluster first: a scheduler that cannot be reached leaves no run behind
            own = None if client is not None else Client(scheduler, workers, study.threads_per_run)
            c = client if client is not None else own.client
            if client is not None or scheduler:
                workers = max(1, len(c.scheduler_info().get("workers", {})))
            futures = {}
            try:
                for r in todo:
                    _write_spec(study, r)
                    r.result = None  # a failed attempt is run again
                for r in sorted(todo, key=_cost, reverse=True):
                    key = f"wcmps-{r.name}-{uuid.uuid4().hex[:8]}"  # a retry is a new task
                    f = c.submit(runner.execute, str(r.folder), key=key, priority=_cost(r),
                                 pure=False)
                    futures[f] = r.name
                times, failed, started = [], 0, time.time()
                write_table()
                pending = set(futures)
                while pending:
                    try:
                        done, pending = wait(pending, timeout=PROGRESS_S,
                                             return_when="FIRST_COMPLETED")
                    except TimeoutError:
                        left = len(todo) - len(times)
                        say(f"study: {len(times)}/{len(todo)} done ({failed} failed), "
                            f"{min(left, workers)} running"
                            f"{_eta(todo, times, workers, started)}, "
                            f"{time.time() - started:.0f} s so far")
                        continue
                    for f in done:
                        r = rows[futures[f]]
                        try:
                            r.result = f.result()
                        except Exception as e:  # the worker itself failed
                            r.result = {"status": "failed",
                                        "message": f"{type(e).__name__}: {e}"}
                        ok = r.result.get("status") == "completed"
                        failed += not ok
                        times.append(r.result.get("wall_time_s") or 0.0)
                        left = len(todo) - len(times)
                        running = min(left, workers)
                        say(f"study: {len(times)}/{len(todo)} done ({failed} failed), "
                            f"{running} running, {left - running} waiting"
                            f"{_eta(todo, times, workers, started)}; {r.name}: "
                            f"{r.result.get('status')}"
                            + ("" if ok else f" ({r.result.get('message', '')[:200]})"))
                        write_table()
            except KeyboardInterrupt:
                for f in futures:
                    f.cancel()
                for r in todo:  # in the table only: the next attempt goes on from the checkpoints
                    if r.result is None and (r.folder / "case.resolved.toml").exists():
                        r.result = {"status": "interrupted", "message": "the study was interrupted"}
                raise
            finally:
                write_table()
                if own is not None:
                    own.close()
    return tabulate(study, plots)


def base_values(case_file, overrides: list[str], keys: list[str]) -> dict[str, str]:
    """The values (TOML texts) the case gives these keys, its defaults filled in."""
    import tomli_w

    from ..case.loader import load_case

    data = load_case(case_file, list(overrides)).model_dump(mode="python", exclude_none=True)
    out = {}
    for key in keys:
        node = data
        for part in key.split("."):
            try:
                node = node[int(part)] if isinstance(node, list) else node[part]
            except (KeyError, IndexError, ValueError):
                raise CaseError("--grid", key, "the case has no such key to vary around its "
                                "value") from None
        out[key] = tomli_w.dumps({"v": node}).split("=", 1)[1].strip()
    return out


def sweep(case, out, grid: list[str], samples: int | None = None, seed: int = 0,
          overrides: list[str] = (), measured=None, scheduler: str | None = None,
          workers: int | None = None, threads_per_run: int = 1, client=None,
          progress: Callable[[str], None] | None = None, one_at_a_time: bool = False) -> list[dict]:
    """Python API of ``wcmps sweep``: ``grid`` as the ``--grid`` texts; returns the table.
    ``one_at_a_time``: the case as it is, then each key at each of its values alone."""
    axes = plan.parse_axes(list(grid), samples)
    keys = [a.key for a in axes]
    if one_at_a_time:
        if samples is not None:
            raise CaseError("--one-at-a-time", None, "varies listed values: expected no --samples")
        points, names = plan.one_at_a_time(axes, base_values(case, overrides, keys))
    else:
        points, names = plan.points(axes, samples, seed), None
    study = plan_study(case, out, points, keys, overrides, measured, threads_per_run, names)
    return execute(study, scheduler, workers, progress, client)
