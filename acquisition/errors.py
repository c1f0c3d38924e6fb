"""Exceptions of the acquisition package."""

from __future__ import annotations

from dhcvt.hysteresis.errors import InvalidParameterError


class RigParameterError(ValueError):
    """A rig parameter file is missing a key or holds a bad value (message names file and key)."""


class RigError(RuntimeError):
    """The rig backend failed (connection lost, protocol violation, simulator blew up)."""


class InterlockTripped(RuntimeError):
    """A safety interlock tripped; ``reason`` says which and why."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


__all__ = ["InterlockTripped", "InvalidParameterError", "RigError", "RigParameterError"]
