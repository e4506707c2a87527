"""Sweeps compiled once per dimension and periodicity.

With the dimension and the presence of a periodic direction as constants the compiler drops
the branches on them from the neighbour loops and vectorizes them (docs/performance.md).
A sweep is written once as ``factory(dim, wrap)``, returning a jitted function (with the
sweep's docstring) whose body takes both from the enclosing scope; ``by_geometry`` builds
the four copies (Numba caches each: a closure's cached code is keyed on the values it
closes over) and returns the function that callers use, which picks the copy from its own
``dim`` and ``periodic`` arguments.
"""

from __future__ import annotations

import inspect


def by_geometry(factory, variants=None):
    """The sweep of ``factory`` for callers: the copies' arguments (among them ``dim`` and
    ``periodic``, which choose the copy) and their docstring.

    With ``variants`` the factory takes a third constant, ``factory(dim, wrap, v)`` for each
    v in it (the terms a sweep adds, e.g. ``stepping.predictor``'s): the sweep returned is
    the first variant's, and ``sweep.variant(v)`` the sweep of another, with the same
    arguments. One kernel, written once, then takes a new term without a new copy."""
    keys = [(d, w) for d in (2, 3) for w in (False, True)]
    if variants is None:
        copies = {k: factory(*k) for k in keys}
    else:
        copies = {k + (v,): factory(*k, v) for k in keys for v in variants}
    first = next(iter(copies.values())).py_func
    for key, c in copies.items():  # where a compiling child process finds each copy
        c.py_func._wcmps_origin = (factory.__module__, first.__name__, key)
    params = list(inspect.signature(first).parameters)
    at_dim, at_periodic = params.index("dim"), params.index("periodic")

    def picking(tail: tuple):
        def sweep(*args):
            dim = args[at_dim]
            return copies[(dim, bool(args[at_periodic][:dim].any())) + tail](*args)

        sweep.__doc__ = first.__doc__
        sweep.__name__ = sweep.__qualname__ = first.__name__
        sweep.copies = copies
        return sweep

    if variants is None:
        return picking(())
    sweep = picking((variants[0],))
    sweep.variant = lambda v: picking((v,))
    return sweep
