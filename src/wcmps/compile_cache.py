"""Where Numba keeps the compiled kernels: one folder per version of the package's source.

Numba checks a cached kernel against the file that defines it, but the kernels inline
formulas from other files (``kernel.py``, ``physics/eos.py``, ``operators.py`` into
``stepping.py`` and ``physics/multiphase.py``): after an edit of a helper it would run the
old code. Keying the whole cache on a hash of every source file of the package makes any
edit, anywhere, a fresh compile. The hash costs about a millisecond at import.

A process never runs a kernel it compiled itself: a child process compiles it into the
cache and this one loads it (``_CompileServer``), so that the first run after an install or
an edit gives the same bits as every later one.

The folder is ``$NUMBA_CACHE_DIR/wcmps-<hash>`` when that variable is set, else
``$XDG_CACHE_HOME/wcmps/numba/<hash>`` (``~/.cache`` by default), else, if neither can be
written, one under the system's temporary folder. The newest few versions are kept.
"""

from __future__ import annotations

import atexit
import hashlib
import os
import pickle
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

KEEP_VERSIONS = 4
_PACKAGE = Path(__file__).resolve().parent


def source_hash(package: Path = _PACKAGE) -> str:
    """SHA-256 over the package's ``.py`` files (their paths and bytes), hex, 16 digits."""
    h = hashlib.sha256()
    for p in sorted(package.rglob("*.py")):
        h.update(p.relative_to(package).as_posix().encode())
        h.update(b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
        return True
    except OSError:
        return False


def cache_folder() -> Path:
    digest = source_hash()
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        candidates = [Path(user) / f"wcmps-{digest}"]
    else:
        xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        candidates = [Path(xdg) / "wcmps" / "numba" / digest]
    candidates.append(Path(tempfile.gettempdir()) / f"wcmps-numba-{os.getuid()}" / digest)
    for folder in candidates:
        if _writable(folder):
            return folder
    raise OSError(f"no writable folder for the compiled kernels among {candidates}")


def _prune(folder: Path) -> None:
    """Keep the newest KEEP_VERSIONS sibling versions (only ours: same naming)."""
    prefix = "wcmps-" if folder.name.startswith("wcmps-") else ""
    siblings = [p for p in folder.parent.iterdir()
                if p.is_dir() and p.name.startswith(prefix) and p != folder
                and len(p.name) == len(folder.name)]
    siblings.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    for p in siblings[KEEP_VERSIONS - 1:]:
        shutil.rmtree(p, ignore_errors=True)


class _CompileServer:
    """A child process that compiles kernels into the cache for this one.

    A kernel compiled in the process that runs it can round differently from the same
    kernel loaded from the cache by a later process (with ``fastmath``, `koshizuka_oka` and
    `poiseuille` states apart in the last bits after 200 steps). Measured, not explained:
    not the hash seed, not the heap, and re-loading the kernel from its file inside the
    compiling process did not help, so something else the compiling process holds differs.
    So this process never compiles a wcmps kernel:
    on a cache miss it asks the child to compile the kernel for the same argument types,
    then loads it from the cache like any later run. One child serves the whole process."""

    def __init__(self):
        self.proc: subprocess.Popen | None = None
        atexit.register(self.close)

    def compile(self, origin: tuple, sig: tuple) -> None:
        if self.proc is None or self.proc.poll() is not None:
            env = dict(os.environ, WCMPS_COMPILE_SERVER="1",
                       PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
            self.proc = subprocess.Popen([sys.executable, "-c", "import wcmps.compile_cache as c; "
                                          "c._serve()"],
                                         stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                         env=env)
        data = pickle.dumps((origin, sig))
        self.proc.stdin.write(struct.pack("<Q", len(data)) + data)
        self.proc.stdin.flush()
        head = self.proc.stdout.read(8)
        if len(head) < 8:
            raise RuntimeError(f"the compiling process ended while compiling {origin}")
        reply = pickle.loads(self.proc.stdout.read(struct.unpack("<Q", head)[0]))
        if reply is not None:
            raise RuntimeError(f"compiling {origin} failed in the compiling process: {reply}")

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.stdin.close()
            self.proc.wait()


_server = _CompileServer()


def origin_of(dispatcher) -> tuple | None:
    """Where a child process finds ``dispatcher``: (module, name, geometry) with the copy
    of a ``specialize.by_geometry`` sweep, or None for a kernel it cannot find."""
    f = dispatcher.py_func
    tag = getattr(f, "_wcmps_origin", None)
    if tag is not None:
        return tag
    if "<locals>" in f.__qualname__:
        return None
    return (f.__module__, f.__qualname__, None)


def _resolve(origin: tuple):
    import importlib

    module, name, geometry = origin
    obj = importlib.import_module(module)
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj.copies[geometry] if geometry is not None else obj


def _in_cache(dispatcher, sig) -> bool:
    """Whether the cache's index lists ``sig`` (and is current): the check Numba's own load
    makes, without loading the kernel, which Numba then does."""
    cache = dispatcher._cache
    key = cache._index_key(sig, dispatcher.targetctx.codegen())
    return key in cache._cache_file._load_index()


def _compile_from_cache_only() -> None:
    """Route this process's compiles of wcmps kernels through the compiling child."""
    from numba.core import sigutils
    from numba.core.dispatcher import Dispatcher

    if getattr(Dispatcher, "_wcmps_from_cache", False):
        return
    compile_ = Dispatcher.compile

    def compile(self, sig):
        origin = None
        if (self._can_compile and self._cache is not None
                and type(self._cache).__name__ == "FunctionCache"
                and getattr(self.py_func, "__module__", "").startswith("wcmps.")):
            args, _ = sigutils.normalize_signature(sig)
            if tuple(args) not in self.overloads:
                origin = origin_of(self)
        if origin is not None and not _in_cache(self, sig):
            _server.compile(origin, sig)
        return compile_(self, sig)  # a cache hit now, but for kernels the child cannot find

    Dispatcher.compile = compile
    Dispatcher._wcmps_from_cache = True


def _serve() -> None:
    """The compiling child: compile what the parent asks, answer None or the error."""
    # Ctrl-C reaches the whole process group: the parent decides, and this child ends when
    # the parent closes the pipe (no traceback of its own on the terminal)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    while True:
        head = stdin.read(8)
        if len(head) < 8:
            return
        origin, sig = pickle.loads(stdin.read(struct.unpack("<Q", head)[0]))
        try:
            _resolve(origin).compile(sig)
            reply = None
        except Exception as e:  # reported by the parent, which names the kernel
            reply = f"{type(e).__name__}: {e}"
        data = pickle.dumps(reply)
        try:
            stdout.write(struct.pack("<Q", len(data)) + data)
            stdout.flush()
        except BrokenPipeError:  # the parent is gone (interrupted while this compiled)
            return


def configure() -> Path:
    """Point Numba's cache at this source version's folder, and run what this process
    compiles from there. Must run before any kernel module is imported: Numba picks the
    folder when it decorates a function."""
    import numba

    folder = cache_folder()
    os.utime(folder)  # newest: kept by _prune
    _prune(folder)
    numba.config.CACHE_DIR = str(folder)
    if not os.environ.get("WCMPS_COMPILE_SERVER"):
        _compile_from_cache_only()
    return folder
