"""What the protocol-v2 transport needs from the target-side control: the ``TargetExecutor`` interface.

The transport (:mod:`acquisition.remote.server` on the target, :mod:`acquisition.remote.client` on
the host) is generic over the block dtypes and over this interface; it never looks inside a row
except for an optional ``period`` field (checked against the block's first period). It is the
interface of ``acquisition.target.executor.TargetExecutor`` (the target-side control layers), plus
the two dtypes, which the transport announces in the handshake::

    executor.configure(documents)             # invalid document -> exception naming it
    samples = executor.run_block(setpoints)    # consecutive periods from executor.next_period
    samples = executor.run_hold(n_periods)     # no set-point: motor holds, drive off
    executor.enter_safe_state(reason)          # motor holds position with bounded torque, drive off
    executor.fault                             # None, or why the target is in its safe state

An interlock inside a block (end stop, overspeed, torque limit, non-finite value) ends the block
at the tripping period: ``run_block`` returns the samples up to and including it and ``fault``
holds the reason. A block the executor refuses (invalid set-point values) raises an exception
(``ValueError``/``RigError``) and is not applied.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class TargetExecutor(Protocol):
    """The target-side control: set-point rows in, sample rows out, period by period."""

    setpoint_dtype: np.dtype
    sample_dtype: np.dtype

    @property
    def period_s(self) -> float:
        """One control period, s (1 kHz: 0.001)."""
        ...

    @property
    def next_period(self) -> int:
        """The period the next set-point block must start at (0 after :meth:`configure`)."""
        ...

    @property
    def fault(self) -> str | None:
        """Why the target is in its safe state (None while it runs normally)."""
        ...

    def configure(self, documents: Any) -> None:
        """Load the parameter documents; reset the period counter. Invalid: raises, naming the document."""
        ...

    def run_block(self, setpoints: np.ndarray) -> np.ndarray:
        """Execute one period per set-point row; the sample rows of the periods executed."""
        ...

    def run_hold(self, n_periods: int) -> np.ndarray:
        """Advance ``n_periods`` without set-points: the motor holds, the drive is off."""
        ...

    def enter_safe_state(self, reason: str) -> None:
        """Motor holds its position with bounded torque, drive torque off; never raises."""
        ...


__all__ = ["TargetExecutor"]
