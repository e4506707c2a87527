"""HDF5 checkpoints for restarting a run.

Layout of a checkpoint file::

    /                 attr "format_version"
    /arrays/<name>    one dataset per state array, dtype and shape as given
    /attrs            attrs holding simple metadata values; anything that HDF5
                      attributes cannot hold faithfully (dicts, None, mixed or
                      nested lists, ...) goes into one JSON string attr "json",
                      which also records the original key order

Files are written atomically, so a run killed while checkpointing leaves the
previous checkpoint untouched, and at most a temporary file behind
(``clean_temporaries``). A file that cannot be read (truncated, corrupted) raises
``CheckpointError``, which names it; ``latest_good_checkpoint`` then falls back to the
previous one.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping
from pathlib import Path

import h5py
import numpy as np

from ..errors import WcmpsError
from .atomic import atomic_write

__all__ = [
    "FORMAT_VERSION",
    "CheckpointError",
    "clean_temporaries",
    "latest_good_checkpoint",
    "checkpoint_name",
    "latest_checkpoint",
    "list_checkpoints",
    "load_checkpoint",
    "prune_checkpoints",
    "save_checkpoint",
]

FORMAT_VERSION = 1

_NAME_RE = re.compile(r"^ckpt_(\d+)\.h5$")
_TMP_RE = re.compile(r"^\..+\.tmp-\d+$")
_JSON_KEY = "json"


class CheckpointError(WcmpsError):
    """A checkpoint file that cannot be read back (exit code 2)."""

    exit_code = 2


def checkpoint_name(step: int) -> str:
    """File name of the checkpoint taken at ``step``: ``ckpt_{step:09d}.h5``."""
    if step < 0:
        raise ValueError(f"step must be non-negative, got {step}")
    return f"ckpt_{step:09d}.h5"


def _native_attr(value: object) -> object | None:
    """Return ``value`` in a form stored as a plain HDF5 attribute, or None.

    Only values that come back with exactly the same Python type qualify;
    lists must be homogeneous so e.g. ``[1, 2.5]`` is not turned into floats.
    """
    if isinstance(value, bool):
        return np.bool_(value)
    if isinstance(value, int):
        return np.int64(value) if -(2**63) <= value < 2**63 else None
    if isinstance(value, float):
        return np.float64(value)
    if isinstance(value, str):
        return value
    if isinstance(value, list) and value:
        kinds = {type(v) for v in value}
        if kinds == {bool}:
            return np.array(value, dtype=np.bool_)
        if kinds == {int} and all(-(2**63) <= v < 2**63 for v in value):
            return np.array(value, dtype=np.int64)
        if kinds == {float}:
            return np.array(value, dtype=np.float64)
    return None


def _from_native_attr(value: object) -> object:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, bytes):
        return value.decode("utf-8")
    return value


def _plain(value: object) -> object:
    """Turn numpy scalars and arrays into Python values so JSON can hold them."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def save_checkpoint(
    path: os.PathLike | str,
    arrays: Mapping[str, np.ndarray],
    attrs: Mapping[str, object],
) -> None:
    """Write ``arrays`` and metadata ``attrs`` to the HDF5 file ``path`` atomically.

    Arrays keep their dtype and shape bit for bit.  ``attrs`` values may be
    int, float, str, bool, lists, nested dicts or None (anything JSON can
    express); numpy scalars and arrays in ``attrs`` are stored as their Python
    equivalents and tuples come back as lists.
    """
    native: dict[str, object] = {}
    structured: dict[str, object] = {}
    for key, value in attrs.items():
        key = str(key)
        value = _plain(value)
        stored = None if key == _JSON_KEY else _native_attr(value)
        if stored is None:
            structured[key] = value
        else:
            native[key] = stored
    # The key order is kept alongside so load returns attrs in saved order.
    # Serialising here, before touching the disk, makes bad metadata fail early.
    structured_json = json.dumps(
        {"values": structured, "order": [str(k) for k in attrs]}, allow_nan=True
    )

    for name in arrays:
        if "/" in name or not name:
            raise ValueError(f"invalid array name {name!r}")

    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w", track_order=True) as f:
            f.attrs["format_version"] = np.int64(FORMAT_VERSION)
            g = f.create_group("arrays", track_order=True)
            for name, a in arrays.items():
                g.create_dataset(name, data=np.asarray(a))
            meta = f.create_group("attrs", track_order=True)
            for key, value in native.items():
                meta.attrs[key] = value
            meta.attrs[_JSON_KEY] = structured_json

    atomic_write(Path(path), write)


def load_checkpoint(path: os.PathLike | str) -> tuple[dict[str, np.ndarray], dict]:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Returns ``(arrays, attrs)`` with the same keys, in the same order, as saved; a file
    that is not a complete checkpoint raises ``CheckpointError`` naming it.
    """
    try:
        return _load(path)
    except CheckpointError:
        raise
    except (OSError, KeyError, ValueError, TypeError, json.JSONDecodeError) as e:
        reason = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise CheckpointError(f"{path}: not a readable checkpoint ({reason})") from None


def _load(path) -> tuple[dict[str, np.ndarray], dict]:
    with h5py.File(path, "r") as f:
        version = int(f.attrs.get("format_version", -1))
        if version != FORMAT_VERSION:
            raise CheckpointError(
                f"{path}: unsupported checkpoint format version {version} "
                f"(expected {FORMAT_VERSION})"
            )
        arrays = {name: ds[()] for name, ds in f["arrays"].items()}
        meta = f["attrs"].attrs
        blob = json.loads(_from_native_attr(meta[_JSON_KEY]))
        values: dict[str, object] = dict(blob["values"])
        for key in meta.keys():
            if key != _JSON_KEY:
                values[key] = _from_native_attr(meta[key])
    attrs = {key: values[key] for key in blob["order"]}
    return arrays, attrs


def list_checkpoints(folder: os.PathLike | str) -> list[tuple[int, Path]]:
    """All ``ckpt_*.h5`` files in ``folder`` as ``(step, path)``, oldest first."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = []
    for p in folder.iterdir():
        m = _NAME_RE.match(p.name)
        if m and p.is_file():
            found.append((int(m.group(1)), p))
    found.sort()
    return found


def latest_checkpoint(folder: os.PathLike | str) -> Path | None:
    """The checkpoint with the highest step number in ``folder``, or None."""
    found = list_checkpoints(folder)
    return found[-1][1] if found else None


def prune_checkpoints(folder: os.PathLike | str, keep: int) -> list[Path]:
    """Delete all but the newest ``keep`` checkpoints; return the deleted paths."""
    if keep < 0:
        raise ValueError(f"keep must be non-negative, got {keep}")
    found = list_checkpoints(folder)
    doomed = [p for _, p in found[: max(len(found) - keep, 0)]]
    for p in doomed:
        p.unlink(missing_ok=True)
    return doomed


def latest_good_checkpoint(folder: os.PathLike | str, warn=None, upto: int | None = None):
    """The newest checkpoint in ``folder`` (at step ``upto`` or before, if given) that reads
    back, as ``(path, arrays, attrs)``, or None. Each newer one that does not read is renamed
    ``*.corrupt`` (so that it is neither tried nor counted again) and reported through
    ``warn(message)``."""
    for step, path in reversed(list_checkpoints(folder)):
        if upto is not None and step > upto:
            continue
        try:
            arrays, attrs = load_checkpoint(path)
        except CheckpointError as e:
            bad = path.with_name(path.name + ".corrupt")
            os.replace(path, bad)
            if warn is not None:
                warn(f"{e}; renamed to {bad.name}, trying the previous checkpoint")
            continue
        return path, arrays, attrs
    return None


def clean_temporaries(folder: os.PathLike | str) -> list[Path]:
    """Remove the temporary files that a process killed mid-write left in ``folder`` and
    its sub-folders (``atomic.temp_path_for``). Only for a folder this process holds the
    lock of: nobody else can be writing them."""
    folder = Path(folder)
    gone = []
    for p in [folder, *[q for q in folder.iterdir() if q.is_dir()]] if folder.is_dir() else []:
        for q in p.iterdir():
            if _TMP_RE.match(q.name) and q.is_file():
                q.unlink(missing_ok=True)
                gone.append(q)
    return gone
