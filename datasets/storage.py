"""The host's storage faults as named conditions: what went wrong, where, what was kept, what to do.

A dataset writer that hits a full disk, a file system gone read-only, an I/O error or a path
that is a file raises :class:`~dhcvt.datasets.errors.DatasetWriteError` with a one-line message
in the style of :class:`~dhcvt.datasets.errors.DatasetError`::

    runs/cpa/data.csv: the file system is full (ENOSPC) while writing the rows from t_s 4.02 s;
    kept 4019 rows, dataset closed 'aborted'; free space on that file system or choose another
    output directory, then run again

The condition comes from the error number alone (never from the operating system's text, which
differs between platforms and languages), as PostgreSQL and SQLite report a full disk as a named
condition rather than as a system message.

>>> import errno
>>> err = storage_error(OSError(errno.EROFS, "Read-only file system"), "/ro/run",
...                     writing="creating the dataset directory", kept="nothing was written")
>>> print(err)  # doctest: +NORMALIZE_WHITESPACE
/ro/run: the file system is read-only (EROFS) while creating the dataset directory; nothing was
written; choose an output directory on a writable file system (or remount it read-write)
"""

from __future__ import annotations

import errno as _errno
import os

from dhcvt.datasets.errors import DatasetWriteError

#: The command that closes a dataset its writer could not close (status 'running' on disk).
RECOVER_COMMAND = "dhcvt datasets recover"

_FREE_SPACE = "free space on that file system or choose another output directory, then run again"
_WRITABLE = "choose an output directory on a writable file system (or remount it read-write)"

#: Error number → (condition, what to do).
_CONDITIONS: dict[int, tuple[str, str]] = {
    _errno.ENOSPC: ("the file system is full", _FREE_SPACE),
    _errno.EDQUOT: ("the disk quota of this user is used up", _FREE_SPACE),
    _errno.EFBIG: ("the file reached the largest size the file system allows",
                   "choose an output directory on another file system"),
    _errno.EROFS: ("the file system is read-only", _WRITABLE),
    _errno.EIO: ("the disk reported an input/output error",
                 "check the disk and its connection (the kernel log names the device), then run again"),
    _errno.EACCES: ("permission denied: this user may not write there",
                    "choose a directory this user may write to"),
    _errno.EPERM: ("the operation is not permitted there", "choose a directory this user may write to"),
    _errno.ENOTDIR: ("a part of the path is a file, not a directory", "choose another output directory"),
    _errno.EEXIST: ("the path exists and is not a directory", "choose a new output directory"),
    _errno.EISDIR: ("the path is a directory where a file was expected", "choose another output path"),
    _errno.ENOENT: ("a directory on the path does not exist (removed during the run?)",
                    "choose an existing location for the output directory"),
    _errno.ENAMETOOLONG: ("the path is too long for the file system", "choose a shorter output path"),
}

#: Error numbers that mean "no room" (the sidecar reserve exists for these).
SPACE_ERRNOS = frozenset({_errno.ENOSPC, _errno.EDQUOT, _errno.EFBIG})


def describe(exc: OSError) -> tuple[str, str]:
    """The named condition of ``exc`` and what to do about it, from its error number only.

    >>> import errno
    >>> describe(OSError(errno.ENOSPC, "No space left on device"))[0]
    'the file system is full (ENOSPC)'
    """
    number = exc.errno
    code = _errno.errorcode.get(number, f"error {number}") if number is not None else type(exc).__name__
    condition, advice = _CONDITIONS.get(
        number if number is not None else -1,
        ("the operating system refused the write", "check the output directory and its file system"),
    )
    return f"{condition} ({code})", advice


def storage_error(
    exc: OSError,
    path: str | os.PathLike[str],
    *,
    writing: str,
    kept: str,
    todo: str | None = None,
    rows_kept: int | None = None,
) -> DatasetWriteError:
    """A :class:`DatasetWriteError` for ``exc``: path, condition, what was being written, kept, to do.

    Parameters
    ----------
    exc : OSError
        The operating system's error (only its error number is used).
    path : path-like
        The file or directory that could not be written.
    writing : str
        What was being written, as a phrase after "while" (``"writing the rows from t_s 4.02 s"``).
    kept : str
        What the dataset keeps (``"kept 4019 rows, dataset closed 'aborted'"``).
    todo : str, optional
        What to do; by default the condition's own advice.
    rows_kept : int, optional
        Data rows kept, for the error's ``rows_kept`` attribute.
    """
    condition, advice = describe(exc)
    where = os.fspath(path)
    return DatasetWriteError(
        f"{where}: {condition} while {writing}; {kept}; {todo or advice}",
        path=where, errno=exc.errno, rows_kept=rows_kept,
    )


def make_directory(path: str | os.PathLike[str], *, what: str) -> None:
    """``mkdir -p path``, with a named :class:`DatasetWriteError` for a refusal (read-only, a file, ...).

    >>> import tempfile, pathlib
    >>> blocker = pathlib.Path(tempfile.mkdtemp()) / "a-file"
    >>> _ = blocker.write_text("x")
    >>> make_directory(blocker / "out", what="the output")  # doctest: +ELLIPSIS +NORMALIZE_WHITESPACE
    Traceback (most recent call last):
    ...
    dhcvt.datasets.errors.DatasetWriteError: .../a-file/out: a part of the path is a file, not a
    directory (ENOTDIR) while creating the output; nothing was written; choose another output
    directory
    """
    target = os.fspath(path)
    if os.path.exists(target) and not os.path.isdir(target):
        raise DatasetWriteError(
            f"{target}: the path exists and is a file, not a directory, while creating {what}; nothing was "
            "written; choose another output directory", path=target)
    try:
        os.makedirs(target, exist_ok=True)
    except OSError as exc:
        raise storage_error(exc, target, writing=f"creating {what}", kept="nothing was written") from None


def recover_hint(dataset_dir: str | os.PathLike[str]) -> str:
    """What to run to close a dataset whose final ``meta.json`` could not be written."""
    return f"once the file system is writable again run `{RECOVER_COMMAND} {os.fspath(dataset_dir)}`"


__all__ = ["RECOVER_COMMAND", "SPACE_ERRNOS", "describe", "make_directory", "recover_hint", "storage_error"]
