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

from typing import Protocol, runtime_checkable

import numpy as np

from dhcvt.acquisition.target.executor import TargetExecutor as _ControlExecutor


@runtime_checkable
class TargetExecutor(_ControlExecutor, Protocol):
    """The target-side control (:class:`dhcvt.acquisition.target.executor.TargetExecutor`:
    ``period_s``, ``next_period``, ``fault``, ``configure``, ``run_block``, ``run_hold``,
    ``enter_safe_state``) plus the row layouts the transport announces in the handshake."""

    setpoint_dtype: np.dtype
    sample_dtype: np.dtype


__all__ = ["TargetExecutor"]
