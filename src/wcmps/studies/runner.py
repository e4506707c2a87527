"""One run of a study, as a Dask task: ``execute(RUN_DIR)``.

The folder holds ``study_run.json`` (the case file, its overrides, the validation whose
metrics to take, the measured profiles to compare with, the thread count). The run goes
into that folder as ``wcmps run`` would write it, then ``result.json`` records how it ended:
``completed`` (with the summary, the metrics and the comparison), ``blew_up`` or ``failed``
(with the message). A folder whose earlier attempt was interrupted goes on from its newest
checkpoint (exactly: the same bits as a run never stopped) unless its validation records a
series while it runs; a failed or blown-up one starts again from the beginning.

The run is made in the worker's process, one at a time per process (the logger and the
thread count are the process's), so that the kernels are loaded once per worker, not once
per run. A worker that dies (a crash, out of memory, a study killed) takes its run with it:
Dask reports the task failed and the folder keeps its checkpoints.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
import traceback
from pathlib import Path

SPEC = "study_run.json"
RESULT = "result.json"
log = logging.getLogger("wcmps")


def read_result(run_dir: Path) -> dict | None:
    try:
        return json.loads((Path(run_dir) / RESULT).read_text())
    except (OSError, ValueError):
        return None


def _lock(run_dir: Path):
    """The folder's lock; a run of a killed study may take a moment to notice and let go."""
    from ..errors import CaseError
    from ..output.lock import FolderLock

    for _ in range(40):
        try:
            return FolderLock(run_dir).acquire()
        except CaseError:
            time.sleep(0.5)
    return FolderLock(run_dir).acquire()


def _compare(run_dir: Path, case, measured: str) -> dict:
    """Profiles at the measured times and their NRMSE (method.md §16); ``nrmse_mean`` is what
    a calibration minimises."""
    from ..analysis.profiles import (read_profiles_csv, run_profiles, write_comparison,
                                     write_profiles_csv)

    times = sorted({t for t, _ in read_profiles_csv(Path(measured))})
    rows, _ = run_profiles(run_dir, case, times)
    write_profiles_csv(run_dir / "profiles.csv", rows)
    results = write_comparison(run_dir, read_profiles_csv(run_dir / "profiles.csv"),
                               Path(measured))
    got = [r["nrmse"] for r in results if r["nrmse"] is not None and math.isfinite(r["nrmse"])]
    out = {f"nrmse.{r['interface']}.t{r['time']:g}": r["nrmse"] for r in results}
    # none where a profile could not be compared (no simulated profile, no point inside it)
    out["nrmse_mean"] = sum(got) / len(got) if got and len(got) == len(results) else None
    return out


def _judge(spec: dict, v, sim, run_dir: Path) -> dict:
    """The validation's metrics of the run (as ``--quick`` judges: no comparison runs)."""
    from ..validation import registry

    return registry.report(spec["validation"], v, run_dir, v.evaluate(sim, run_dir, True), {
        "l0": sim.model.l0, "particles": sim.model.particles.n, "steps": sim.model.steps,
        "wall_time_s": sim.stats["wall_time_s"], "quick": True,
        "overrides": list(spec["overrides"])})["metrics"]


def run(run_dir: Path) -> dict:
    """The run described by ``run_dir/study_run.json``, in this process; writes and returns
    its result."""
    from ..case.loader import load_case
    from ..errors import BlowUp
    from ..model import Model
    from ..output.atomic import atomic_write_text
    from ..output.checkpoint import list_checkpoints
    from ..output.folder import clear_run, setup_logging
    from ..simulation import Simulation
    from ..threads import request
    from ..validation import registry

    run_dir = Path(run_dir)
    spec = json.loads((run_dir / SPEC).read_text())
    lock = _lock(run_dir)
    try:
        before = read_result(run_dir)
        if before is not None and before.get("status") == "completed":
            return before  # finished by an earlier task while this one waited for the lock
        v = registry.CASES.get(spec["validation"]) if spec.get("validation") else None
        resume = (before is None and (run_dir / "case.resolved.toml").exists()
                  and list_checkpoints(run_dir / "checkpoints") and not (v and v.monitor))
        if not resume:
            clear_run(run_dir, (RESULT,))
        setup_logging(run_dir, console=False)  # the study's terminal shows its own progress
        request(spec.get("threads"))
        t0 = time.time()
        result = {"status": "completed", "message": "", "attempt_started": t0,
                  "resumed": bool(resume)}
        try:
            if resume:
                resolved = run_dir / "case.resolved.toml"
                sim = Simulation.resume(load_case(resolved), run_dir, str(resolved))
            else:
                case = load_case(spec["case"], spec["overrides"])
                sim = Simulation(Model(case, spec["case"]), run_dir, spec["case"])
                sim.prepare()
            sim.progress_bar = False  # the workers share the study's terminal
            if v and v.monitor:
                sim.on_step = v.monitor()
            sim.overrides = list(spec["overrides"])
            result["summary"] = sim.run()
            if v is not None:
                try:
                    result["metrics"] = _judge(spec, v, sim, run_dir)
                except Exception as e:  # the run stands; its table row says why no metrics
                    log.error("%s", traceback.format_exc())
                    result["message"] = (f"no metrics ({spec['validation']}): "
                                         f"{type(e).__name__}: {e}")
            if spec.get("measured"):
                result["compare"] = _compare(run_dir, sim.model.case, spec["measured"])
        except BlowUp as e:
            result |= {"status": "blew_up", "message": str(e)}
            summary = run_dir / "summary.json"
            if summary.exists():
                result["summary"] = json.loads(summary.read_text())
        except Exception as e:  # recorded; the study goes on with the other runs
            log.error("%s", traceback.format_exc())
            result |= {"status": "failed", "message": f"{type(e).__name__}: {e}"}
        result["wall_time_s"] = time.time() - t0
        atomic_write_text(run_dir / RESULT, json.dumps(result, indent=2, default=str) + "\n")
        return result
    finally:
        lock.release()


_ONE_AT_A_TIME = threading.Lock()


def execute(run_dir: str) -> dict:
    """The Dask task: the run in ``run_dir``, its result."""
    with _ONE_AT_A_TIME:
        try:
            return run(Path(run_dir))
        finally:
            for h in list(log.handlers):  # the run's log file
                h.close()
                log.removeHandler(h)
