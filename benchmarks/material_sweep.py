"""The materials sweep alone (|E|, C, p̃, ρ: physics/multiphase.py) on a case's state, its
copies alternately in one process, the best of many calls (docs/performance.md, "The
corrected velocity gradient"):

    python benchmarks/material_sweep.py [CASE] [--calls 300] [--threads 1] [--set K=V ...]

CASE is a shipped case's name (default erodible_dam_break) or a case file; after 20 steps
the sweep is called over the moving grains with the operator as written and with the
corrected velocity gradient (``physics.velocity_gradient``), ``--calls`` times each,
alternately, and the best time of each is printed (ms). A best of many short calls is what a
shared host's bursts of load disturb least; run the script from two checkouts, alternately,
to compare their default copies.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from wcmps.case.loader import load_case
from wcmps.model import Model
from wcmps.physics import multiphase
from wcmps.threads import set_threads
from wcmps.validation.registry import cases_dir


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", nargs="?", default="erodible_dam_break")
    ap.add_argument("--calls", type=int, default=300)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args()
    set_threads(a.threads)
    file = Path(a.case) if a.case.endswith(".toml") else cases_dir() / f"{a.case}.toml"
    case = load_case(file, a.set)
    m = Model(case, str(file))
    for _ in range(20):
        m.step()
    ext = multiphase.EXTRAPOLATED if m.wall_velocity.extrapolated else 0
    copies = {"as written": ext, "corrected": ext | multiphase.CORRECTED}

    def call(terms: int) -> float:
        sweep = multiphase.material_state.variant(terms)
        t = time.perf_counter()
        m.material_sweep(m.moving_sediment_rows, sweep)
        return time.perf_counter() - t

    best = {}
    for name, terms in copies.items():  # compiled before the timing
        call(terms)
        best[name] = float("inf")
    for _ in range(a.calls):
        for name, terms in copies.items():
            best[name] = min(best[name], call(terms))
    print(f"{file.name}: {m.particles.n} particles, {len(m.moving_sediment_rows)} grains swept, "
          f"{a.threads} thread(s), best of {a.calls}: "
          + ", ".join(f"{k} {v * 1e3:.3f} ms" for k, v in best.items()))


if __name__ == "__main__":
    main()
