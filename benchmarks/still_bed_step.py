"""The step time of a run's state with its still bed and with every grain moving, in one
process, alternately (docs/performance.md, "The still bed"):

    python benchmarks/still_bed_step.py RUN_DIR [--steps 1500] [--rounds 2] [--threads 2]

RUN_DIR is a ``wcmps run`` folder of a case with ``physics.still_bed_depth`` set; its
newest checkpoint is resumed, 100 steps are run to warm up, then each block of ``--steps``
steps (first with the still bed, then with its marks cleared and no new ones) prints
ms a step, the particles held still, particle-steps/s and the stage times (ms a step).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from wcmps.case.loader import load_case
from wcmps.simulation import Simulation
from wcmps.threads import set_threads


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    set_threads(a.threads)
    file = a.run / "case.resolved.toml"
    m = Simulation.resume(load_case(file), a.run, str(file)).model
    bed = m.still_bed
    if bed is None:
        raise SystemExit(f"{file}: physics.still_bed_depth is 0: no still bed to compare")
    for _ in range(100):
        m.step()
    for _ in range(a.rounds):
        for label, still in (("still bed", bed), ("all moving", None)):
            m.still_bed = still
            if still is None:
                m.particles.still[:] = 0
            m.rebuild()
            timers: dict[str, float] = {}
            t0 = time.perf_counter()
            for _ in range(a.steps):
                m.step(timers)
            dt = (time.perf_counter() - t0) / a.steps
            P = m.particles
            stages = ", ".join(f"{k} {v / a.steps * 1e3:.2f}"
                               for k, v in sorted(timers.items(), key=lambda kv: -kv[1]))
            print(f"{label}: {dt * 1e3:.3f} ms/step, {P.n} particles ({int(P.still.sum())} "
                  f"still), {P.n / dt / 1e6:.2f} M particle-steps/s; ms: {stages}", flush=True)


if __name__ == "__main__":
    main()
