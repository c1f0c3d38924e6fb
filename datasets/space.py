"""How much room a dataset needs, and the refusal to start a run that cannot fit.

A data row of ``data.csv`` (``datasets/FORMAT.md``) is at most, in bytes,

    (24 + 1) for ``t_s``  +  (d_c + 1) per counter  +  (19 + 1) per other column,

where 24 is the longest ``repr`` of a float (``-1.2345678901234567e-308``), ``d_c`` the digits
of the largest count ``2**counter_bits - 1`` and 19 the longest ``%.12g`` text
(``-1.23456789012e-100``); each cell is followed by a comma or the line end. A dataset of
``n`` rows needs at most ``n`` such rows, the header and the room of its ``meta.json`` (the
running one, the writer's reserve for the final one and a temporary copy): ``SIDECAR_BYTES``.
The bound is what the writer can write, not what it usually writes (the simulator's CPA rows are
about half of it), so a run refused here might have fitted: ``--force`` is for those who know better.

>>> row_bytes_max(["t_s", "flywheel_counts", "load_counts", "motor_counts", "ratio_desired"], 32)
78
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Sequence
from pathlib import Path

from dhcvt.datasets.dataset import COUNT_SUFFIX, TIME_COLUMN
from dhcvt.datasets.errors import InsufficientSpaceError

#: Longest text of ``t_s`` (Python ``repr`` of a float) and of any other float cell (``%.12g``).
TIME_CELL_MAX = 24
FLOAT_CELL_MAX = 19

#: Room of the sidecars, bytes: meta.json, the writer's reserve for the final one, a temporary copy.
SIDECAR_BYTES = 96 * 1024


def row_bytes_max(columns: Sequence[str], counter_bits: int = 32) -> int:
    """Largest number of bytes of one ``data.csv`` row for ``columns``, separators and ``\\n`` included.

    Parameters
    ----------
    columns : sequence of str
        The dataset's columns (``t_s`` first).
    counter_bits : int
        Width of the widest encoder counter, bits.
    """
    count_cell = len(str(2 ** int(counter_bits) - 1))
    total = 0
    for name in columns:
        if name == TIME_COLUMN:
            total += TIME_CELL_MAX + 1
        elif name.endswith(COUNT_SUFFIX):
            total += count_cell + 1
        else:
            total += FLOAT_CELL_MAX + 1
    return total


def dataset_bytes_max(columns: Sequence[str], n_rows: int, counter_bits: int = 32) -> int:
    """Largest size of a dataset of ``n_rows`` rows, bytes: rows, header and sidecars."""
    header = len(",".join(columns)) + 1
    return int(n_rows) * row_bytes_max(columns, counter_bits) + header + SIDECAR_BYTES


def _existing_ancestor(path: Path) -> Path:
    """``path`` or its nearest existing parent (where the file system is asked)."""
    path = path.absolute()
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return Path(path.anchor)  # pragma: no cover - the root always exists


def free_bytes(path: str | os.PathLike[str]) -> int:
    """Free bytes (for this user) on the file system that holds, or would hold, ``path``."""
    return int(shutil.disk_usage(_existing_ancestor(Path(path))).free)


def _size_text(n_bytes: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if abs(n_bytes) < 1024 or unit == "GiB":
            return f"{n_bytes:.0f} {unit}" if unit == "B" else f"{n_bytes:.1f} {unit}"
        n_bytes /= 1024
    raise AssertionError("unreachable")  # pragma: no cover


def require_free_space(path: str | os.PathLike[str], need_bytes: int, *, what: str) -> None:
    """Refuse (one line) when the file system of ``path`` has less free space than ``need_bytes``.

    Parameters
    ----------
    path : path-like
        The output directory (need not exist yet: its nearest existing parent is asked).
    need_bytes : int
        Bytes needed (e.g. a sum of :func:`dataset_bytes_max`).
    what : str
        What needs them (``"the cpa dataset (40001 rows of 20 columns)"``).

    Raises
    ------
    InsufficientSpaceError
        Naming the path, the need, the free space and what to do.
    """
    free = free_bytes(path)
    if free < need_bytes:
        where = os.fspath(path)
        raise InsufficientSpaceError(
            f"{where}: {what} needs up to {_size_text(need_bytes)} but its file system has "
            f"{_size_text(free)} free; refused before the run started (nothing written, the rig not "
            "moved); free space or choose another output directory, or give --force to start anyway",
            path=where, rows_kept=None,
        )


__all__ = [
    "FLOAT_CELL_MAX",
    "SIDECAR_BYTES",
    "TIME_CELL_MAX",
    "dataset_bytes_max",
    "free_bytes",
    "require_free_space",
    "row_bytes_max",
]
