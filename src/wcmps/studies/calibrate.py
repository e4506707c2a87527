"""``wcmps calibrate``: the parameters that minimise the NRMSE of a case's profiles against
measured ones (``wcmps compare``, method.md §16), found by Optuna's TPE sampler in batches
of one trial per Dask worker.

Each trial is a run of the study, ``DIR/runs/trial-NNN``; re-running the same command takes
the trials already made (an interrupted one goes on from its checkpoint, a failed one is
tried once more) and goes on up to the budget. One calibration at a time holds DIR.
"""

from __future__ import annotations

import json
import logging
import math
import re
import shutil
import sys
from pathlib import Path

from ..errors import CaseError
from ..output.atomic import atomic_write_text
from ..output.lock import FolderLock
from . import plan, runner, sweep as sweep_mod

OBJECTIVE = "compare.nrmse_mean"


_TRIAL = re.compile(r"trial-(\d{3,})")


def _name(n: int) -> str:
    return f"trial-{n:03d}"


def _existing(out: Path) -> list[tuple[int, dict]]:
    trials = []
    for spec in (out / "runs").glob("trial-*/" + runner.SPEC):
        m = _TRIAL.fullmatch(spec.parent.name)
        if m and spec.parent.name == _name(int(m.group(1))):
            trials.append((int(m.group(1)), json.loads(spec.read_text())["params"]))
    return sorted(trials)


def _value(result: dict | None) -> float | None:
    """The trial's objective; None for a trial that failed or could not be compared."""
    if not result or result.get("status") != "completed":
        return None
    v = (result.get("compare") or {}).get("nrmse_mean")
    return v if v is not None and math.isfinite(v) else None


def calibrate(case, out, measured, params: list[str], budget: int = 20, seed: int = 0,
              overrides: list[str] = (), scheduler: str | None = None,
              workers: int | None = None, threads_per_run: int = 1, client=None,
              progress=None) -> dict:
    """Python API of ``wcmps calibrate``; ``params`` as the ``--param KEY=LO:HI`` texts.
    Returns the best trial (also ``DIR/best.json``)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if budget < 1:
        raise CaseError("--budget", str(budget), "expected a positive number of trials")
    axes = plan.parse_axes(list(params), budget, "--param")
    keys = [a.key for a in axes]
    dists = {a.key: optuna.distributions.FloatDistribution(a.lo, a.hi) for a in axes}
    out = Path(out)
    say = progress or (lambda s: print(s, file=sys.stderr, flush=True))

    def study_of(trials: list[tuple[int, dict]]):
        return sweep_mod.plan_study(case, out, [p for _, p in trials], keys, overrides,
                                    measured, threads_per_run,
                                    names=[_name(n) for n, _ in trials], option="--param")

    trials = _existing(out)
    for n, p in trials:
        if set(p) != set(keys) or any(not a.lo <= float(p[a.key]) <= a.hi for a in axes):
            raise CaseError(str(out / "runs" / _name(n)), None, "holds a trial of "
                            "another calibration (other parameters or ranges): give the "
                            "calibration another -o DIR")
    # checked before the cluster starts: a bad key, value or measured file is exit 2 at once
    # (both ends of every range and its middle)
    for f in (0.0, 0.5, 1.0):
        study_of(trials + [(-1, {a.key: repr(a.lo + f * (a.hi - a.lo)) for a in axes})])
    sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=min(10, max(3, budget // 3)))
    opt = optuna.create_study(direction="minimize", sampler=sampler)
    out.mkdir(parents=True, exist_ok=True)
    lock = FolderLock(out).acquire()  # the whole calibration, batches and tables
    own = None
    try:
        if client is None:
            own = sweep_mod.Client(scheduler, workers or min(budget, sweep_mod.default_workers(
                threads_per_run)), threads_per_run)
            client = own.client
        batch = max(1, len(client.scheduler_info().get("workers", {})))
        run = dict(progress=say, client=client, plots=False, lock=False)
        if trials:  # interrupted ones of an earlier attempt, and once more the failed ones
            sweep_mod.execute(study_of(trials), **run)
        results = {n: runner.read_result(out / "runs" / _name(n)) for n, _ in trials}
        for n, p in trials:
            v = _value(results[n])
            opt.add_trial(optuna.trial.create_trial(
                params={k: float(x) for k, x in p.items()}, distributions=dists, value=v,
                state=optuna.trial.TrialState.COMPLETE if v is not None
                else optuna.trial.TrialState.FAIL))
        while len(trials) < budget:
            asked = [opt.ask(dists) for _ in range(min(batch, budget - len(trials)))]
            first = trials[-1][0] + 1 if trials else 0
            trials += [(first + i, {k: repr(t.params[k]) for k in keys})
                       for i, t in enumerate(asked)]
            # the new trials only: a failed one is not tried again in every batch
            sweep_mod.execute(study_of(trials), rerun_failed=False, **run)
            for i, t in enumerate(asked):
                v = _value(runner.read_result(out / "runs" / _name(first + i)))
                if v is None:
                    opt.tell(t, state=optuna.trial.TrialState.FAIL)
                else:
                    opt.tell(t, v)
            best = opt.best_trial if any(t.value is not None for t in opt.trials) else None
            if best is not None:
                say(f"calibrate: {len(trials)}/{budget} trials, best NRMSE "
                    f"{100 * best.value:.2f} % at " + ", ".join(
                        f"{k} = {v:.6g}" for k, v in best.params.items()))
        if own is not None:
            own.close()
            own = None
        rows = sweep_mod.tabulate(study_of(trials)) if trials else []
        done = [(n, _value(runner.read_result(out / "runs" / _name(n)))) for n, _ in trials]
        done = [(n, v) for n, v in done if v is not None]
        if not done:
            raise CaseError(str(out), None, "no trial completed with a comparison: see the "
                            "trials' run.log and results.csv")
        n, v = min(done, key=lambda nv: (nv[1], nv[0]))
        best_dir = out / "runs" / _name(n)
        for png in best_dir.glob("compare_*.png"):
            shutil.copyfile(png, out / f"best_{png.name}")
        best = {"trial": n, "run": str(best_dir), "nrmse_mean": v,
                "params": {k: float(p) for k, p in dict(trials)[n].items()},
                "trials": len(trials), "completed": len(done)}
        atomic_write_text(out / "best.json", json.dumps(best, indent=2) + "\n")
    finally:
        if own is not None:
            own.close()
        lock.release()
    logging.getLogger("wcmps").info("best: %s", best)
    return best | {"table": rows}
