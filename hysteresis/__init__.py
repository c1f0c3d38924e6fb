"""Hysteresis models (Prandtl-Ishlinskii family), their inverses and export.

Pure mathematics: this package never opens a rig or a port, and reads or writes only its own
compensator document format.
"""

from hysteresis.errors import (
    CompensatorFormatError,
    InvalidParameterError,
    NotFittedError,
    NotInvertibleError,
)

__all__ = [
    "CompensatorFormatError",
    "InvalidParameterError",
    "NotFittedError",
    "NotInvertibleError",
]
