"""Particle state as a struct of arrays with spare capacity (method.md §2).

Arrays are allocated to ``capacity`` rows and the first ``n`` are live, so later open
boundaries can insert and remove particles without reallocating every step. Every
particle carries a stable integer ``id`` that survives sorting, insertion and removal.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

# Particle kinds (method.md §2). Stored as uint8.
FLUID = 0
WALL = 1
DUMMY = 2
INFLOW = 3
OUTFLOW = 4
KIND_NAMES = {FLUID: "fluid", WALL: "wall", DUMMY: "dummy", INFLOW: "inflow", OUTFLOW: "outflow"}

# Phases (method.md §1). Boundary particles carry the phase of the material they imitate.
WATER = 0
SEDIMENT = 1
PHASE_NAMES = {WATER: "water", SEDIMENT: "sediment"}

# name -> (dtype, per-dimension vector?)
FIELDS: dict[str, tuple[type, bool]] = {
    "x": (np.float64, True),
    "u": (np.float64, True),
    "p": (np.float64, False),
    "nd": (np.float64, False),  # number density
    "noff": (np.float64, False),  # its offset o of the enhanced scheme (physics/diffusion.py)
    "rho": (np.float64, False),
    "rho0": (np.float64, False),
    "eta": (np.float64, False),
    "e_mag": (np.float64, False),  # strain-rate magnitude |E| (method.md §7)
    "conc": (np.float64, False),  # sediment volume fraction C (§3)
    "p_s": (np.float64, False),  # effective granular pressure (§8)
    "inertial": (np.float64, False),  # inertial number I (§9.2)
    "kind": (np.uint8, False),
    "phase": (np.uint8, False),
    # the still bed (physics/still_bed.py): 1 for a grain held at rest; the mean velocity
    "still": (np.uint8, False),
    "u_mean": (np.float64, True),
    "id": (np.int64, False),
}


@dataclass
class Particles:
    """Struct-of-arrays particle store; ``view(name)`` gives the live rows."""

    dim: int
    capacity: int
    n: int = 0
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    next_id: int = 0
    # One array per (dtype, row shape) that the next permute gathers into (see permute).
    spare: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if not self.arrays:
            for name, (dtype, vec) in FIELDS.items():
                shape = (self.capacity, self.dim) if vec else (self.capacity,)
                self.arrays[name] = np.zeros(shape, dtype=dtype)

    def __getattr__(self, name: str) -> np.ndarray:
        arrays = self.__dict__.get("arrays")
        if arrays is not None and name in arrays:
            return arrays[name][: self.__dict__["n"]]
        raise AttributeError(name)

    def __setattr__(self, name: str, value) -> None:
        # ``P.x += d`` would rebind a view of the live rows, which the next permute leaves
        # behind: assign into the array (``P.x[:] += d``)
        if name in FIELDS:
            raise AttributeError(f"assign into Particles.{name}[:], not to it")
        super().__setattr__(name, value)

    def add(self, x: np.ndarray, kind: int, phase: int, **values: np.ndarray | float) -> np.ndarray:
        """Append particles at positions ``x``; returns their row indices."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        m = len(x)
        if self.n + m > self.capacity:
            self.grow(max(self.n + m, int(self.capacity * 1.5) + 16))
        rows = np.arange(self.n, self.n + m)
        for a in self.arrays.values():  # rows past n hold stale values (or none: permute)
            a[rows] = 0
        self.arrays["x"][rows] = x
        self.arrays["kind"][rows] = kind
        self.arrays["phase"][rows] = phase
        self.arrays["id"][rows] = np.arange(self.next_id, self.next_id + m)
        for name, v in values.items():
            self.arrays[name][rows] = v
        self.next_id += m
        self.n += m
        return rows

    def grow(self, capacity: int) -> None:
        for name, a in self.arrays.items():
            b = np.zeros((capacity,) + a.shape[1:], dtype=a.dtype)
            b[: self.n] = a[: self.n]
            self.arrays[name] = b
        self.spare.clear()
        self.capacity = capacity

    def permute(self, order: np.ndarray) -> None:
        """Reorder live rows: row k becomes old row order[k] (spatial sort).

        Each array is gathered into a spare one of its dtype and shape, which takes its
        place; the array it replaces becomes the spare for the next of that kind. One
        parallel pass per array and no copy back, for a spare per kind (33 B per particle
        in 2D)."""
        n = self.n
        for name, a in self.arrays.items():
            key = (a.dtype.str, a.shape[1:])
            b = self.spare.pop(key, None)
            if b is None or b.shape != a.shape:
                b = np.empty_like(a)
            (_take_rows if a.ndim == 2 else _take)(a[:n], order, b[:n])
            self.arrays[name] = b
            self.spare[key] = a

    def compact(self, keep: np.ndarray) -> None:
        """Drop the live rows where ``keep`` is False, preserving order (ids are kept)."""
        m = int(keep.sum())
        for a in self.arrays.values():
            a[:m] = a[: self.n][keep]
        self.n = m

    def counts(self) -> dict[str, int]:
        kinds = np.bincount(self.kind, minlength=len(KIND_NAMES))
        return {KIND_NAMES[k]: int(kinds[k]) for k in KIND_NAMES}

    def state(self) -> dict[str, np.ndarray]:
        """Live arrays, copied, for checkpoints."""
        return {name: a[: self.n].copy() for name, a in self.arrays.items()}

    @classmethod
    def from_state(cls, dim: int, state: dict[str, np.ndarray], next_id: int, spare: float = 0.1) -> "Particles":
        n = len(state["x"])
        p = cls(dim=dim, capacity=max(16, int(n * (1 + spare))))
        for name, a in state.items():
            p.arrays[name][:n] = a
        p.n = n
        p.next_id = next_id
        return p


@njit(parallel=True, cache=True)
def _take(a, order, out):
    for k in prange(a.shape[0]):
        out[k] = a[order[k]]


@njit(parallel=True, cache=True)
def _take_rows(a, order, out):
    for k in prange(a.shape[0]):
        for c in range(a.shape[1]):
            out[k, c] = a[order[k], c]
