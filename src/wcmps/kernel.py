"""Weight function and the reference-lattice constants n0 and λ (method.md §2)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit


@njit(inline="always", cache=True)
def weight(r: float, re: float) -> float:
    """W(r) = (1 - r/r_e)^3 for r < r_e, else 0 (method.md §2). Branch-free, so that the
    neighbour loops that call it can vectorize."""
    q = max(1.0 - r / re, 0.0)
    return q * q * q


@njit(inline="always", cache=True)
def weight_slope(r: float, re: float) -> float:
    """−W'(r) = 3 (1 − r/r_e)² / r_e for r < r_e, else 0."""
    q = max(1.0 - r / re, 0.0)
    return 3.0 * q * q / re


@njit(inline="always", cache=True)
def weight_slope_over_r(r: float, re: float) -> float:
    """−W'(r)/r: the pair factor of the conservative pressure force, the gradient of the
    same W that the number density sums."""
    return weight_slope(r, re) / r


@njit(inline="always", cache=True)
def support(r2: float, re2: float):
    """(r², inside) for a listed pair: one beyond r_e (the list keeps the pairs within the
    skin too) or a coincident one is evaluated at r = r_e, where W and W' vanish, so it
    adds nothing and the neighbour loops carry no branch on it. In disordered flow that
    branch is taken at random: mispredicted, it cost the predictor a third of its time."""
    inside = (r2 < re2) & (r2 > 0.0)
    return (r2 if inside else re2), inside


def weight_np(r: np.ndarray, re: float) -> np.ndarray:
    """Vectorised weight for reference code and geometry set-up."""
    q = np.clip(1.0 - np.asarray(r) / re, 0.0, None)
    return q**3


@dataclass(frozen=True)
class LatticeConstants:
    """n0, λ and m1 = Σ −W'(r) r of a particle with full support in the initial lattice."""

    n0: float
    lam: float
    m1: float
    re: float
    dim: int


def lattice_constants(l0: float, re: float, dim: int) -> LatticeConstants:
    """n0 = Σ W and λ = Σ r² W / Σ W over a full square (2D) or cubic (3D) lattice.

    The discrete λ (not the continuous r_e²/7) keeps ⟨∇²|x|²⟩ = 2D exact on the lattice
    (method.md §2, §4); m1 = Σ −W'(r) r normalises the conservative pressure force so that
    it is exact for a linear pressure on the lattice.
    """
    k = int(math.ceil(re / l0)) + 1
    ax = np.arange(-k, k + 1, dtype=float) * l0
    grids = np.meshgrid(*([ax] * dim), indexing="ij")
    r = np.sqrt(sum(g**2 for g in grids)).ravel()
    r = r[r > 0.0]
    w = weight_np(r, re)
    n0 = float(w.sum())
    lam = float((r**2 * w).sum() / n0)
    q = np.clip(1.0 - r / re, 0.0, None)
    m1 = float((3.0 * q * q * r / re).sum())
    return LatticeConstants(n0=n0, lam=lam, m1=m1, re=re, dim=dim)
