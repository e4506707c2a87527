"""The particle store: reordering and insertion keep every field with its particle."""

import numpy as np

from wcmps.particles import FIELDS, FLUID, WATER, Particles


def _filled(n: int, dim: int, rng) -> Particles:
    P = Particles(dim=dim, capacity=n + 8)
    P.add(rng.random((n, dim)), FLUID, WATER)
    for name, a in P.arrays.items():
        if name != "id":
            a[:n] = (rng.random(a[:n].shape) * 200).astype(a.dtype)
    return P


def test_permute_moves_every_field_with_its_particle():
    rng = np.random.default_rng(3)
    for dim in (2, 3):
        P = _filled(500, dim, rng)
        for _ in range(3):  # the spare arrays change places with the live ones each time
            order = rng.permutation(P.n)
            want = {name: getattr(P, name)[order].copy() for name in FIELDS}
            P.permute(order)
            for name in FIELDS:
                assert np.array_equal(getattr(P, name), want[name]), name


def test_added_particles_start_from_zero_after_a_permute():
    """Rows past n of a spare array that took a field's place hold whatever it held."""
    rng = np.random.default_rng(4)
    P = _filled(100, 2, rng)
    P.permute(rng.permutation(P.n))
    P.permute(rng.permutation(P.n))
    rows = P.add(np.zeros((5, 2)), FLUID, WATER, p=7.0)
    assert np.all(P.p[rows] == 7.0)
    for name in ("u", "eta", "nd", "p_s", "conc"):
        assert np.all(getattr(P, name)[rows] == 0.0), name
