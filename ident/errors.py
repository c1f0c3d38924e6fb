"""Exceptions of the identification package."""

from __future__ import annotations

from dhcvt.datasets.errors import DatasetError
from dhcvt.hysteresis.errors import InvalidParameterError


class IdentificationError(ValueError):
    """The data cannot support the requested fit (too short, no excitation, did not converge)."""


__all__ = ["DatasetError", "IdentificationError", "InvalidParameterError"]
