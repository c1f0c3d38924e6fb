"""Exceptions of the dataset format and of the host's storage."""

from __future__ import annotations


class DatasetError(ValueError):
    """A dataset file, column or metadata key is missing or malformed.

    The message names the file, the column or key, and what was expected.
    """


class DatasetWriteError(DatasetError):
    """The host could not write a dataset: its file system is full, read-only, failing or refuses.

    The message names the path, the condition, what was being written, what was kept and what
    to do (:func:`dhcvt.datasets.storage.storage_error` builds it); the operating system's own
    text never reaches the user.

    Attributes
    ----------
    path : str
        The file or directory that could not be written.
    errno : int or None
        The operating system's error number (``errno.ENOSPC``, ...), ``None`` for a refusal
        before anything was tried (not enough free space).
    rows_kept : int or None
        Data rows the dataset keeps (``None`` when no dataset was created).
    """

    def __init__(self, message: str, *, path: str = "", errno: int | None = None,
                 rows_kept: int | None = None) -> None:
        super().__init__(message)
        self.path = path
        self.errno = errno
        self.rows_kept = rows_kept


class InsufficientSpaceError(DatasetWriteError):
    """Refused before a run: the output file system has less free space than the datasets need."""


__all__ = ["DatasetError", "DatasetWriteError", "InsufficientSpaceError"]
