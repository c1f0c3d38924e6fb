"""Exceptions of the dataset format."""

from __future__ import annotations


class DatasetError(ValueError):
    """A dataset file, column or metadata key is missing or malformed.

    The message names the file, the column or key, and what was expected.
    """


__all__ = ["DatasetError"]
