"""Command line: ``wcmps run | restart | info | validate | profiles | snapshots | animate |
compare | bench | sweep | converge | calibrate``."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from .errors import CaseError, WcmpsError
from .output.folder import check_output, clear_run, setup_logging

log = logging.getLogger("wcmps")


def _threads(n: int | None) -> None:
    """``--threads N`` fixes the count; without it the runs measure it (threads.py)."""
    from .threads import request

    request(n)


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return n


def _positive_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        x = float("nan")
    if not 0 < x < float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return x


def _overrides(a) -> list[str]:
    """The --set texts, and --allow-large as the schema key it stands for."""
    return list(a.set or []) + (["numerics.allow_large=true"] if a.allow_large else [])


def _model(case, file: str):
    from .model import Model

    try:
        return Model(case, file)
    except MemoryError:  # past the size check with numerics.allow_large
        raise CaseError(file, None, "not enough memory to build the case") from None


def cmd_run(a) -> int:
    from .case.loader import load_case
    from .output.lock import FolderLock
    from .simulation import Simulation

    case = load_case(a.case, _overrides(a))
    out = Path(a.output)
    # Everything that can fail on bad input happens before OUT is touched.
    check_output(out)
    if (out / "case.resolved.toml").exists() and not a.overwrite:
        raise CaseError(str(out), None, "already holds a run: use `wcmps restart` to continue it "
                        "or --overwrite to replace it")
    model = _model(case, str(a.case))
    _threads(a.threads)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CaseError(str(out), None, f"cannot make the output folder ({e.strerror})") from None
    with FolderLock(out):  # a run still writing there keeps it: nothing is replaced
        if a.overwrite:
            clear_run(out)
        setup_logging(out, a.quiet)
        sim = Simulation(model, out, str(a.case))
        sim.prepare()
        summary = sim.run()
        _plots(out, sim)
    print(json.dumps({k: summary[k] for k in ("status", "steps", "physical_time", "wall_time_s",
                                               "particle_steps_per_s")}))
    return 0


def _plots(out: Path, sim) -> None:
    from .analysis.plots import plot_probes, snapshot

    snapshot(sim.model, out / "snapshot_final.png")
    if sim.probes.active:
        plot_probes(out / "probes.csv", out / "probes.png")


def cmd_restart(a) -> int:
    from .case.geometry import check_size
    from .case.loader import load_case
    from .output.lock import FolderLock
    from .simulation import Simulation

    out = Path(a.output)
    resolved = out / "case.resolved.toml"
    if not resolved.exists():
        raise CaseError(str(resolved), None, "not found: OUT must hold a run made by `wcmps run`")
    overrides = list(a.set or [])
    if a.end is not None:
        overrides.append(f"time.end={a.end}")
    case = load_case(resolved, overrides)
    check_size(case, str(resolved))  # a new end time can ask for an absurd number of steps
    with FolderLock(out):  # before anything in OUT changes
        _threads(a.threads)
        setup_logging(out, a.quiet)
        sim = Simulation.resume(case, out, str(resolved), step=a.from_step)
        if overrides:
            from .case.loader import dump_case
            from .output.atomic import atomic_write_text

            atomic_write_text(resolved, dump_case(case))
        summary = sim.run()
        _plots(out, sim)
    print(json.dumps({k: summary[k] for k in ("status", "steps", "physical_time", "wall_time_s")}))
    return 0


def cmd_info(a) -> int:
    from .case.loader import load_case

    case = load_case(a.case, _overrides(a))
    m = _model(case, str(a.case))
    info = {
        "case": case.case.name, "dim": m.dim, "l0": m.l0, "re_over_l0": m.re / m.l0,
        "particles": m.particles.counts(), "total": m.particles.n, "n0": m.n0,
        "lambda_over_l0sq": m.lattice.lam / m.l0**2, "c0": case.physics.c0,
        "dt": m.dt, "dt_limit": m.dt_limit, "relaxation_s": case.time.relaxation,
        "steps_estimate": int((case.time.relaxation + case.time.end) / m.dt),
    }
    if m.movers:
        info["moving_walls"] = m.movers.describe(case.time.end)
    if m.open:
        info["open_boundaries"] = m.open.describe()
    print(json.dumps(info, indent=2))
    return 0


def cmd_validate(a) -> int:
    from .validation import registry

    setup_logging(None, a.quiet)  # each case's log and its progress go to stderr
    overrides = tuple(_overrides(a))
    if a.all:
        root = Path(a.output or "validation")
        check_output(root)
        _threads(a.threads)
        summary = {}
        for name in registry.CASES:
            r = registry.run(name, root / name, quick=a.quick, overrides=overrides)
            summary[name] = r["pass"]
            print(f"{name:20s} {'PASS' if r['pass'] else 'FAIL'}", flush=True)
        return 0 if all(summary.values()) else 1
    if a.list or not a.name:
        for name, v in registry.CASES.items():
            print(f"{name:20s} {v.summary}")
        return 0
    if a.from_run:
        if a.quick or overrides:
            raise WcmpsError("--from-run judges the run as it was made: no --quick or --set")
        result = registry.judge_run(a.name, Path(a.from_run))
        print(json.dumps(result, indent=2))
        return 0 if result["pass"] else 1
    out = Path(a.output or f"validation/{a.name}")
    check_output(out)
    _threads(a.threads)
    result = registry.run(a.name, out, quick=a.quick, overrides=overrides)
    print(json.dumps(result, indent=2))
    return 0 if result["pass"] else 1


def _times(text: str) -> list[float]:
    try:
        return [float(t) for t in text.split(",")]
    except ValueError:
        raise CaseError("--times", None, f"expected comma-separated times, got {text!r}") from None


def cmd_snapshots(a) -> int:
    from .analysis.plots import LABELS, write_snapshots
    from .case.loader import load_case

    out = Path(a.output)
    case = load_case(out / "case.resolved.toml")
    fields = a.fields.split(",")
    bad = [f for f in fields if f not in LABELS]
    if bad:
        raise CaseError("--fields", None, f"expected some of {sorted(LABELS)}, got {bad}")
    paths = write_snapshots(out, case, _times(a.times), fields,
                            vectors=a.vectors or a.vector_cell is not None, cell=a.vector_cell)
    print(json.dumps({"snapshots": [str(p) for p in paths]}))
    return 0


def _time_range(text: str) -> tuple[float | None, float | None]:
    """START,END with either end left empty for open."""
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        lo, hi = (float(x) if x.strip() else None for x in parts)
    except ValueError:
        raise CaseError("--times", None, f"expected START,END (s; either may be left out), got "
                        f"{text!r}") from None
    if lo is not None and hi is not None and hi < lo:
        raise CaseError("--times", None, f"expected START <= END, got {text!r}")
    return lo, hi


def _run_folder(out: Path):
    from .case.loader import load_case

    resolved = out / "case.resolved.toml"
    if not out.is_dir():
        what = "this is a file" if out.exists() else "not found"
        raise CaseError(str(out), None, f"{what}: expected the output folder of a run "
                        "(`wcmps run CASE -o OUT`)")
    if not resolved.is_file():
        raise CaseError(str(resolved), None, "not found: OUT must hold a run made by `wcmps run`")
    return load_case(resolved)


def cmd_animate(a) -> int:
    from .analysis.animation import animate

    out = Path(a.output)
    case = _run_folder(out)
    times = _time_range(a.times) if a.times is not None else None

    def progress(k: int, n: int) -> None:
        if not a.quiet and (k == 1 or k == n or k % max(1, n // 20) == 0):
            print(f"animate: frame {k} of {n}", file=sys.stderr, flush=True)

    result = animate(out, case, a.field, output=a.file, fps=a.fps, every=a.every, times=times,
                     vectors=a.vectors or a.vector_cell is not None, cell=a.vector_cell,
                     progress=progress)
    print(json.dumps(result))
    return 0


def cmd_profiles(a) -> int:
    from .analysis.plots import overlay
    from .analysis.profiles import run_profiles, write_profiles_csv
    from .case.loader import load_case

    out = Path(a.output)
    case = load_case(out / "case.resolved.toml")
    rows, series = run_profiles(out, case, _times(a.times), a.width)
    write_profiles_csv(out / "profiles.csv", rows)
    overlay(out / "profiles.png", f"{case.case.name}: profiles", "x (m)", "elevation (m)", series)
    print(json.dumps({"profiles": str(out / "profiles.csv"), "rows": len(rows)}))
    return 0


def cmd_compare(a) -> int:
    from .analysis.profiles import read_profiles_csv, write_comparison

    out = Path(a.output)
    sim_path = out / "profiles.csv"
    if not sim_path.exists():
        raise CaseError(str(sim_path), None, "not found: run `wcmps profiles OUT --times ...` first")
    results = write_comparison(out, read_profiles_csv(sim_path), Path(a.measured),
                               a.time_tolerance)
    print(json.dumps(results, indent=2))
    return 0


def cmd_bench(a) -> int:
    from .bench import run_bench

    _threads(None)
    print(json.dumps(run_bench(sizes=a.sizes, steps=a.steps, threads=a.threads, cases=a.cases,
                               repeats=a.repeats, overrides=a.set), indent=2))
    return 0


def _study_args(a) -> dict:
    return {"overrides": _overrides(a), "scheduler": a.scheduler, "workers": a.workers,
            "threads_per_run": a.threads_per_run}


def _study_exit(rows: list[dict]) -> int:
    """0 when every run completed, 1 when one failed or blew up (recorded in the table)."""
    return 0 if all(r["status"] == "completed" for r in rows) else 1


def cmd_sweep(a) -> int:
    from .studies import sweep

    rows = sweep(a.case, a.output, a.grid, samples=a.samples, seed=a.seed,
                 measured=a.measured, one_at_a_time=a.one_at_a_time, **_study_args(a))
    print(json.dumps({"results": str(Path(a.output) / "results.csv"), "runs": len(rows),
                      "completed": sum(r["status"] == "completed" for r in rows)}))
    return _study_exit(rows)


def cmd_converge(a) -> int:
    from .studies import converge

    rep = converge(a.case, a.output, levels=a.levels, ratio=a.ratio, metrics=a.metric,
                   measured=a.measured, **_study_args(a))
    print(json.dumps(rep, indent=2))
    return 0 if all(s == "completed" for s in rep["status"]) else 1


def cmd_calibrate(a) -> int:
    from .studies import calibrate

    best = calibrate(a.case, a.output, a.measured, a.param, budget=a.budget, seed=a.seed,
                     **_study_args(a))
    best.pop("table")
    print(json.dumps(best, indent=2))
    return 0


def _study_parser(sub, name: str, help: str, description: str):
    s = sub.add_parser(name, help=help, description=description)
    s.add_argument("case", metavar="CASE.toml")
    s.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="the study's folder: DIR/runs/<run>, DIR/results.csv, DIR/plots")
    s.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a key of every run")
    s.add_argument("--allow-large", action="store_true", help=ALLOW_LARGE)
    s.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://host:8786 (default: a "
                   "LocalCluster on this machine, closed at the end)")
    s.add_argument("--workers", type=_positive_int, metavar="N",
                   help="runs at a time on the LocalCluster (default: cores / threads per run)")
    s.add_argument("--threads-per-run", type=_positive_int, default=1, metavar="T",
                   help="compute threads of each run (default 1)")
    return s


BENCH_CASES = ("dam_break_2d_water", "erodible_dam_break_2phase")
ALLOW_LARGE = ("build a case past the size check (memory, steps): numerics.allow_large = true, "
               "see docs/case-reference.md")


class _Parser(argparse.ArgumentParser):
    """A command-line mistake is one line, like every other error (``--help`` shows usage);
    subcommands inherit the class."""

    def error(self, message: str):
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="wcmps", description="WC-MPS water–sediment solver")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a case file")
    r.add_argument("case")
    r.add_argument("-o", "--output", required=True, help="output folder OUT")
    r.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a key")
    r.add_argument("--threads", type=_positive_int,
                   help="compute threads (default: measured while it runs, threads.py)")
    r.add_argument("--overwrite", action="store_true", help="replace a run already in OUT")
    r.add_argument("--allow-large", action="store_true", help=ALLOW_LARGE)
    r.add_argument("-q", "--quiet", action="store_true")
    r.set_defaults(func=cmd_run)
    s = sub.add_parser("restart", help="continue a run from its latest checkpoint")
    s.add_argument("output")
    s.add_argument("--end", type=float, help="new end time (s)")
    s.add_argument("--from", dest="from_step", type=int, metavar="STEP",
                   help="the kept checkpoint to go on from, by step (default: the newest "
                   "readable one); the later ones are removed")
    s.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE")
    s.add_argument("--threads", type=_positive_int)
    s.add_argument("-q", "--quiet", action="store_true")
    s.set_defaults(func=cmd_restart)
    i = sub.add_parser("info", help="particle counts, n0, lambda and the time step of a case")
    i.add_argument("case")
    i.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE")
    i.add_argument("--allow-large", action="store_true", help=ALLOW_LARGE)
    i.set_defaults(func=cmd_info)
    v = sub.add_parser("validate", help="run a shipped validation case and check its metrics")
    v.add_argument("name", nargs="?")
    v.add_argument("-o", "--output")
    v.add_argument("--list", action="store_true")
    v.add_argument("--all", action="store_true", help="run every case into OUT/NAME")
    v.add_argument("--quick", action="store_true", help="coarse, short version (for tests)")
    v.add_argument("--threads", type=_positive_int)
    v.add_argument("--allow-large", action="store_true", help=ALLOW_LARGE)
    v.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="change the shipped case (e.g. particles.l0=0.025); recorded in metrics.json")
    v.add_argument("--from-run", metavar="OUT",
                   help="judge a finished run in OUT (made with `wcmps run`, maybe continued "
                   "with `wcmps restart`) instead of running the case; metrics.json and "
                   "report.md go into OUT (seawall_scour)")
    v.add_argument("-q", "--quiet", action="store_true", help="no log or progress on stderr")
    v.set_defaults(func=cmd_validate)
    pr = sub.add_parser("profiles", help="free-surface and bed profiles of a run at given times")
    pr.add_argument("output")
    pr.add_argument("--times", required=True, help="comma-separated times (s)")
    pr.add_argument("--width", type=float, help="column width (m); default 2 l0")
    pr.set_defaults(func=cmd_profiles)
    sn = sub.add_parser("snapshots", help="PNG snapshots of a run coloured by phase, speed, ...")
    sn.add_argument("output")
    sn.add_argument("--times", required=True, help="comma-separated times (s)")
    sn.add_argument("--fields", default="phase,speed", help="comma-separated: phase, speed, "
                    "pressure, volume_fraction, viscosity, effective_pressure, strain_rate")
    sn.add_argument("--vectors", action="store_true",
                    help="draw arrows of the mean fluid velocity in square cells over the "
                    "colours, with a key in m/s; written as snapshot_<field>_vectors_t<time>.png")
    sn.add_argument("--vector-cell", type=_positive_float, metavar="M",
                    help="side of the vector cells (m), implies --vectors; default 4 l0, "
                    "coarser where that would give more than 80 cells across")
    sn.set_defaults(func=cmd_snapshots)
    an = sub.add_parser(
        "animate", help="GIF or MP4 animation of a run's VTK snapshots coloured by a field",
        description="Animate a run from the VTK snapshots listed in OUT/particles.pvd: the "
        "particles coloured by FIELD (colour limits fixed over the animation: 0..1 for phase, "
        "else from a sample of the frames), walls grey, the time on each frame. Writes a GIF, "
        "or an MP4 when FILE ends in .mp4 (needs imageio-ffmpeg: pip install imageio-ffmpeg). "
        "Frames are written as they are drawn. Progress (frame k of n) goes to stderr, a JSON "
        "line with the file and the frame count to stdout.")
    an.add_argument("output", metavar="OUT", help="output folder of a run")
    an.add_argument("--field", default="phase", help="one of: " + ", ".join(
        ("phase", "speed", "pressure", "volume_fraction", "viscosity", "effective_pressure",
         "strain_rate")) + " (default phase)")
    an.add_argument("--fps", type=_positive_float, default=10.0,
                    help="frames per second (default 10; at most 50 for a GIF)")
    an.add_argument("--every", type=_positive_int, default=1, metavar="N",
                    help="use every N-th VTK frame (default 1: all)")
    an.add_argument("--times", metavar="START,END",
                    help="only the frames between these times (s); either may be left out, "
                    "e.g. 5, for from 5 s on")
    an.add_argument("--output", dest="file", metavar="FILE",
                    help="the file to write, .gif or .mp4 (default OUT/animation_<field>.gif)")
    an.add_argument("--vectors", action="store_true",
                    help="velocity arrows as in `wcmps snapshots --vectors` (one key for all "
                    "frames)")
    an.add_argument("--vector-cell", type=_positive_float, metavar="M",
                    help="side of the vector cells (m), implies --vectors")
    an.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    an.set_defaults(func=cmd_animate)
    cp = sub.add_parser("compare", help="NRMSE of a run's profiles against measured ones")
    cp.add_argument("output")
    cp.add_argument("--measured", required=True, help="CSV: time, x, elevation, interface")
    cp.add_argument("--time-tolerance", type=float, default=1e-6,
                    help="largest |t_measured − t_profile| matched (s)")
    cp.set_defaults(func=cmd_compare)
    b = sub.add_parser("bench", help="throughput benchmark (JSON)")
    b.add_argument("--sizes", type=int, nargs="+", default=[25_000, 100_000])
    b.add_argument("--steps", type=int, default=50, help="timed steps per block")
    b.add_argument("--repeats", type=int, default=3,
                   help="blocks per thread count, alternating; figures are their medians")
    b.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    b.add_argument("--cases", nargs="+", choices=list(BENCH_CASES), default=list(BENCH_CASES),
                   help="water-only dam break and/or the two-phase erodible dam break")
    b.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a key of every benchmarked case, e.g. "
                   "--set \"physics.scheme='enhanced'\"")
    b.set_defaults(func=cmd_bench)
    sw = _study_parser(sub, "sweep", "runs of a case over a grid of keys (Dask), one table",
                       "Run CASE.toml for every combination of the --grid values (or --samples "
                       "N Latin-hypercube points over KEY=LO:HI ranges), each run in "
                       "DIR/runs/<name>, on a Dask cluster. Writes DIR/results.csv (one row per "
                       "run: the swept values, status, wall time, every scalar of summary.json, "
                       "of the validation's metrics when CASE is a shipped validation case, "
                       "and of the comparison with --measured) and DIR/plots/<metric>_vs_<key>"
                       ".png. Re-running skips completed runs, goes on with interrupted ones "
                       "from their checkpoints and starts failed ones again.")
    sw.add_argument("--grid", action="append", required=True, metavar="KEY=V1,V2,...",
                    help="values of a key (TOML, commas inside [...] or quotes kept), or "
                    "KEY=LO:HI with --samples; repeat for more keys (cartesian product)")
    sw.add_argument("--samples", type=_positive_int, metavar="N",
                    help="N Latin-hypercube points over the KEY=LO:HI ranges")
    sw.add_argument("--seed", type=int, default=0, help="seed of --samples (default 0)")
    sw.add_argument("--one-at-a-time", action="store_true",
                    help="instead of the product: the case as it is (run 'base'), then each "
                    "key at each of its values with the others at the case's (a sensitivity "
                    "table)")
    sw.add_argument("--measured", metavar="FILE.csv",
                    help="profiles (time, x, elevation, interface) to compare each run with: "
                    "NRMSE per time and interface, and their mean, in the table")
    sw.set_defaults(func=cmd_sweep)
    cv = _study_parser(sub, "converge", "the case at l0, l0/r, l0/r^2: order, Richardson, GCI",
                       "Run CASE.toml at --levels spacings l0, l0/r, ... (a sweep of "
                       "particles.l0) and report for each metric the observed order of "
                       "convergence, its Richardson estimate and the grid convergence index: "
                       "DIR/converge.json, DIR/plots/convergence_<metric>.png.")
    cv.add_argument("--levels", type=_positive_int, default=3, help="number of spacings (>= 3)")
    cv.add_argument("--ratio", type=_positive_float, default=2.0, help="refinement ratio r")
    cv.add_argument("--metric", action="append", metavar="NAME",
                    help="a column of results.csv (the metrics. prefix may be left out); "
                    "default: every metric that changes with l0")
    cv.add_argument("--measured", metavar="FILE.csv", help="as for `wcmps sweep`")
    cv.set_defaults(func=cmd_converge)
    ca = _study_parser(sub, "calibrate", "parameters that best match measured profiles (Optuna)",
                       "Minimise the mean NRMSE of CASE's profiles against --measured over the "
                       "--param ranges with Optuna's TPE sampler, one trial per Dask worker at a "
                       "time: every trial in DIR/results.csv, the best in DIR/best.json and its "
                       "overlay on the measurement in DIR/best_compare_*.png.")
    ca.add_argument("--measured", required=True, metavar="FILE.csv",
                    help="profiles: time, x, elevation, interface (free_surface or bed)")
    ca.add_argument("--param", action="append", required=True, metavar="KEY=LO:HI",
                    help="a parameter and its range; repeat for more")
    ca.add_argument("--budget", type=_positive_int, default=20, help="trials in all (default 20)")
    ca.add_argument("--seed", type=int, default=0, help="the sampler's seed (default 0)")
    ca.set_defaults(func=cmd_calibrate)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except WcmpsError as e:
        print(f"wcmps: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print("wcmps: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
