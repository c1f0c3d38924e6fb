"""Exceptions of the identification package."""

from __future__ import annotations

from hysteresis.errors import InvalidParameterError


class DatasetError(ValueError):
    """A dataset file, column or metadata key is missing or malformed.

    The message names the file, the column or key, and what was expected.
    """


class IdentificationError(ValueError):
    """The data cannot support the requested fit (too short, no excitation, did not converge)."""


__all__ = ["DatasetError", "IdentificationError", "InvalidParameterError"]
