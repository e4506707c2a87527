"""``wcmps calibrate``: the parameters that minimise the NRMSE of a case's profiles against
measured ones (``wcmps compare``, method.md §16), found by Optuna's TPE sampler in batches
of one trial per Dask worker.

Each trial is a run of the study, ``DIR/runs/trial-NNN``; re-running the same command takes
the trials already made as they are (an interrupted one goes on from its checkpoint) and
goes on up to the budget.
"""

from __future__ import annotations

import json
import logging
import shutil
import sys
from pathlib import Path

from ..errors import CaseError
from ..output.atomic import atomic_write_text
from . import plan, runner, sweep as sweep_mod

OBJECTIVE = "compare.nrmse_mean"


def _existing(out: Path) -> list[tuple[int, dict]]:
    trials = []
    for spec in sorted((out / "runs").glob("trial-*/" + runner.SPEC)):
        try:
            n = int(spec.parent.name.split("-", 1)[1])
        except ValueError:
            continue
        trials.append((n, json.loads(spec.read_text())["params"]))
    return sorted(trials)


def _value(result: dict | None) -> float | None:
    if not result or result.get("status") != "completed":
        return None
    return (result.get("compare") or {}).get("nrmse_mean")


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
                                    names=[f"trial-{n:03d}" for n, _ in trials])

    trials = _existing(out)
    for n, p in trials:
        if set(p) != set(keys) or any(not a.lo <= float(p[a.key]) <= a.hi for a in axes):
            raise CaseError(str(out / "runs" / f"trial-{n:03d}"), None, "holds a trial of "
                            "another calibration (other parameters or ranges): give the "
                            "calibration another -o DIR")
    # checked before the cluster starts: a bad key, value or measured file is exit 2 at once
    study_of(trials or [(0, {a.key: repr(a.lo) for a in axes})])
    sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=min(10, max(3, budget // 3)))
    opt = optuna.create_study(direction="minimize", sampler=sampler)
    own = None
    if client is None:
        own = sweep_mod.Client(scheduler, workers or min(budget, sweep_mod.default_workers(
            threads_per_run)), threads_per_run)
        client = own.client
    batch = max(1, len(client.scheduler_info().get("workers", {})))
    try:
        if trials:  # interrupted or failed ones of an earlier attempt first
            sweep_mod.execute(study_of(trials), progress=say, client=client, plots=False)
        results = {n: runner.read_result(out / "runs" / f"trial-{n:03d}") for n, _ in trials}
        for n, p in trials:
            v = _value(results[n])
            opt.add_trial(optuna.trial.create_trial(
                params={k: float(x) for k, x in p.items()}, distributions=dists, value=v,
                state=optuna.trial.TrialState.COMPLETE if v is not None
                else optuna.trial.TrialState.FAIL))
        while len(trials) < budget:
            asked = [opt.ask(dists) for _ in range(min(batch, budget - len(trials)))]
            first = len(trials)
            trials += [(first + i, {k: repr(t.params[k]) for k in keys})
                       for i, t in enumerate(asked)]
            sweep_mod.execute(study_of(trials), progress=say, client=client, plots=False)
            for i, t in enumerate(asked):
                v = _value(runner.read_result(out / "runs" / f"trial-{first + i:03d}"))
                if v is None:
                    opt.tell(t, state=optuna.trial.TrialState.FAIL)
                else:
                    opt.tell(t, v)
            best = opt.best_trial if any(t.value is not None for t in opt.trials) else None
            if best is not None:
                say(f"calibrate: {len(trials)}/{budget} trials, best NRMSE "
                    f"{100 * best.value:.2f} % at " + ", ".join(
                        f"{k} = {v:.6g}" for k, v in best.params.items()))
    finally:
        if own is not None:
            own.close()
    rows = sweep_mod.tabulate(study_of(trials)) if trials else []
    done = [(n, _value(runner.read_result(out / "runs" / f"trial-{n:03d}"))) for n, _ in trials]
    done = [(n, v) for n, v in done if v is not None]
    if not done:
        raise CaseError(str(out), None, "no trial completed with a comparison: see the trials' "
                        "run.log and results.csv")
    n, v = min(done, key=lambda nv: (nv[1], nv[0]))
    best_dir = out / "runs" / f"trial-{n:03d}"
    for png in best_dir.glob("compare_*.png"):
        shutil.copyfile(png, out / f"best_{png.name}")
    best = {"trial": n, "run": str(best_dir), "nrmse_mean": v,
            "params": {k: float(p) for k, p in dict(trials)[n].items()},
            "trials": len(trials), "completed": len(done)}
    atomic_write_text(out / "best.json", json.dumps(best, indent=2) + "\n")
    logging.getLogger("wcmps").info("best: %s", best)
    return best | {"table": rows}
