"""One process at a time in an output folder.

A second `wcmps run` or `restart` into a folder that a live run is writing would interleave
checkpoints and snapshots of two trajectories. The lock is an exclusive ``flock`` on
``OUT/.lock``: the kernel drops it when its process ends, however it ends (kill -9
included), so a killed run never leaves a folder locked.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from ..errors import CaseError

LOCK_NAME = ".lock"


class FolderLock:
    """Holds ``folder/.lock`` from ``acquire()`` until ``release()`` or the process's end."""

    def __init__(self, folder: Path):
        self.path = Path(folder) / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> "FolderLock":
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise CaseError(str(self.path.parent), None, f"in use by a running wcmps "
                            f"(pid {holder}); wait for it to end or choose another folder") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing drops the flock
            self._fd = None

    def __enter__(self) -> "FolderLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
