"""How many threads the kernels use: measured while the run goes, not assumed.

A step is a chain of short parallel loops, each ending at a barrier. When another process
keeps a core busy, the thread that shares that core is descheduled for whole time slices
and every barrier waits for it: on 2 cores, 2 threads then ran `koshizuka_oka` 11 times
slower than 1. So by default the run measures: it times a block of steps at each candidate
count (1 and every power of two up to the cores Numba has), keeps the fastest, and measures
again every ``period`` seconds of wall time, so a load that comes or goes during a long run
is followed. The kernels write each particle from one thread only and reduce across threads
only with max/min, so the thread count never changes the results (tests/test_restart.py).
"""

from __future__ import annotations

import logging
import time

log = logging.getLogger("wcmps")


_requested: int | None = None


def request(n: int | None) -> None:
    """A thread count asked for (``--threads``): runs use it instead of measuring."""
    global _requested
    _requested = n or None
    if n:
        set_threads(n)


def requested() -> int | None:
    return _requested


def available() -> int:
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)


def set_threads(n: int) -> None:
    import numba

    numba.set_num_threads(max(1, min(n, available())))


class ThreadChooser:
    """Feed it each step's wall time (``step_done``); it sets the thread count."""

    def __init__(self, fixed: int | None = None, block_steps: int = 20, min_block_s: float = 0.05,
                 period: float = 30.0):
        top = available()
        self.fixed = fixed
        if fixed:
            self.candidates = [min(fixed, top)]
        else:
            self.candidates = sorted({1, top} | {k for k in (2, 4, 8, 16, 32, 64) if k < top})
        self.block_steps, self.min_block_s, self.period = block_steps, min_block_s, period
        self.choice = self.candidates[-1]
        self.steps_at: dict[int, int] = {}
        self.probes = 0
        self._trial: dict[int, float] = {}
        self._skip = 3  # the first steps compile the kernels: no measure of the threads
        self._begin_trial()

    def _begin_trial(self) -> None:
        if len(self.candidates) == 1:
            self._k = None
            set_threads(self.choice)
            return
        self._k = 0
        self._trial = {}
        self._block = [0, 0.0]
        set_threads(self.candidates[0])

    def step_done(self, seconds: float) -> None:
        """One step took ``seconds`` of wall time at the current count."""
        n = self.candidates[self._k] if self._k is not None else self.choice
        self.steps_at[n] = self.steps_at.get(n, 0) + 1
        if self._skip:
            self._skip -= 1
            return
        if self._k is None:
            if len(self.candidates) > 1 and time.monotonic() >= self._next_trial:
                self._begin_trial()
            return
        b = self._block
        b[0] += 1
        b[1] += seconds
        if b[0] < self.block_steps or b[1] < self.min_block_s:
            return
        self._trial[n] = b[1] / b[0]
        self._k += 1
        if self._k < len(self.candidates):
            self._block = [0, 0.0]
            set_threads(self.candidates[self._k])
            return
        best = min(self._trial, key=self._trial.get)
        if best != self.choice or self.probes == 0:
            log.info("threads: %d (%s per step)", best, ", ".join(
                f"{k}: {1e3 * v:.3g} ms" for k, v in sorted(self._trial.items())))
        self.choice = best
        self.probes += 1
        self._k = None
        self._next_trial = time.monotonic() + self.period
        set_threads(best)

    def report(self) -> dict:
        return {"mode": "fixed" if self.fixed else "measured", "choice": self.choice,
                "steps_at": {str(k): v for k, v in sorted(self.steps_at.items())},
                "last_trial_ms_per_step": {str(k): 1e3 * v for k, v in sorted(self._trial.items())}}
