"""A small file system for the storage-fault tests: a size-limited tmpfs where the test may mount
one (root, ``mount`` permitted), else a fault-injecting stand-in with the same limit.

``small_filesystem(path, size_kib)`` mounts a tmpfs of ``size_kib`` KiB at ``path`` and always
unmounts it (in a ``finally``); it yields ``True`` when mounted. When mounting is not permitted
it yields ``False`` and the caller installs :class:`FullDisk` (the dataset writer's ``data.csv``
refuses with ``ENOSPC`` after ``limit`` bytes, after a partial write, as a real full disk does)
and a matching free-space figure.
"""

from __future__ import annotations

import collections
import errno
import os
import shutil
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def small_filesystem(path: Path, size_kib: int) -> Iterator[bool]:
    path.mkdir(parents=True, exist_ok=True)
    if shutil.which("mount") is None or not hasattr(os, "geteuid") or os.geteuid() != 0:
        yield False
        return
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={int(size_kib)}k,mode=0755", "tmpfs", str(path)],
                          capture_output=True, timeout=10, check=False)
    if done.returncode != 0:
        yield False
        return
    try:
        yield True
    finally:
        if subprocess.run(["umount", str(path)], capture_output=True, timeout=10, check=False).returncode != 0:
            subprocess.run(["umount", "-l", str(path)], capture_output=True, timeout=10, check=False)


def remount(path: Path, mode: str) -> None:
    """Remount the tmpfs at ``path`` read-only (``'ro'``) or read-write (``'rw'``)."""
    subprocess.run(["mount", "-o", f"remount,{mode}", str(path)], capture_output=True, timeout=10, check=True)


class FullDisk:
    """``data.csv`` on a disk that holds ``limit`` more bytes, then fails with ``error``."""

    def __init__(self, path: Path, limit: int, error: int = errno.ENOSPC) -> None:
        self._fh = open(path, "ab", buffering=0)
        self.left = int(limit)
        self.error = error

    def write(self, data: Any) -> int:
        if self.left <= 0:
            raise OSError(self.error, os.strerror(self.error))
        n = min(len(data), self.left)
        self.left -= n
        return self._fh.write(bytes(data[:n]))

    def fileno(self) -> int:
        return self._fh.fileno()

    def close(self) -> None:
        self._fh.close()


DiskUsage = collections.namedtuple("DiskUsage", "total used free")
