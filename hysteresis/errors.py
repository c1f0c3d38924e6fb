"""Exceptions of the hysteresis package (they subclass the built-ins they refine)."""

from __future__ import annotations


class InvalidParameterError(ValueError):
    """A parameter or argument has a value outside what the model accepts."""


class NotFittedError(ValueError, AttributeError):
    """A fitted attribute or ``predict`` was used before ``fit``."""


class NotInvertibleError(ValueError):
    """The model has no inverse (for example, a weight sum that is not strictly positive)."""


class CompensatorFormatError(ValueError):
    """A compensator document is malformed, of an unknown version, or carries bad values."""


class UnrepresentableDataError(ValueError):
    """The data show what a rate-independent monotone hysteresis model cannot represent
    (non-monotone branch, butterfly or inverted loop, strong rate dependence)."""
