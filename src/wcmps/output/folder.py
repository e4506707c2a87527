"""An output folder: checked before anything is written to it, and the run's log in it."""

from __future__ import annotations

import logging
import os
import shutil
import sys
from pathlib import Path

from ..errors import CaseError

log = logging.getLogger("wcmps")


def check_output(out: Path) -> None:
    """OUT must be a folder that exists or can be made, and writable: refused before the
    model is built, so that nothing is written anywhere on bad input."""
    try:
        if out.exists() and not out.is_dir():
            raise CaseError(str(out), None, "expected a folder for the output; this is a file")
        parent = out
        while not parent.exists():
            parent = parent.parent
    except OSError as e:  # a folder on the way that may not be searched
        raise CaseError(str(out), None, f"cannot reach the output ({e.strerror})") from None
    if not parent.is_dir():
        raise CaseError(str(out), None, f"cannot make the output folder: {parent} is a file")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise CaseError(str(out), None, f"cannot write the output: {parent} is not writable")


# what a run (`wcmps run`, a study's run and its evaluation) writes into OUT
RUN_FOLDERS = ("vtk", "checkpoints")
RUN_FILES = ("particles.pvd", "summary.json", "probes.csv", "run.log", "case.resolved.toml",
             "metrics.json", "report.md", "profiles.csv", "compare.json", "probes.png",
             "snapshot_final.png")


def clear_run(out: Path, extra: tuple[str, ...] = ()) -> None:
    """Removes an earlier run's output from ``out`` (and the files ``extra`` names), so that
    nothing of it is mistaken for the new run's; anything else in ``out`` stays."""
    for sub in RUN_FOLDERS:
        shutil.rmtree(out / sub, ignore_errors=True)
    for f in RUN_FILES + extra:
        (out / f).unlink(missing_ok=True)
    for f in out.glob("compare_*.png"):
        f.unlink()


def setup_logging(out: Path | None, quiet: bool = False, console: bool = True) -> None:
    """The log to stderr (``quiet``: warnings only; ``console=False``: none) and to
    ``out/run.log``."""
    log.setLevel(logging.INFO)
    log.handlers.clear()
    if console:
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter("%(message)s"))
        h.setLevel(logging.WARNING if quiet else logging.INFO)
        log.addHandler(h)
    if out is not None:
        f = logging.FileHandler(out / "run.log")
        f.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        log.addHandler(f)
