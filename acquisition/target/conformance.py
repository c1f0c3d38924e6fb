"""Conformance checks of a :class:`~acquisition.target.executor.TargetExecutor`.

:func:`check_executor` drives any executor through the behaviour the interface promises and
raises ``AssertionError`` naming the first broken promise. Used by the tests on the simulator
target; a transport that exposes a remote target as an executor (protocol v2) or the C
reference target can be checked with the same calls. With ``reference`` (a factory of an
in-process :class:`~acquisition.target.sim_target.SimTarget` on the same rig and seed) the
samples must also equal the in-process target's, field for field.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from dhcvt.acquisition.target.blocks import (
    DRIVE_TORQUE,
    MODE_RATIO,
    SAMPLE_DTYPE,
    STATUS_HOLD_FILL,
    STATUS_SAFE,
    BlockError,
    setpoint_block,
)
from dhcvt.acquisition.target.executor import TargetDocuments, TargetExecutor


def conformance_setpoints(first_period: int, n_periods: int) -> np.ndarray:
    """A short block that uses the ratio mode, its soft start and a drive torque."""
    sp = setpoint_block(first_period, n_periods)
    sp["control_mode"] = MODE_RATIO
    sp["ratio_ref"] = 0.5
    sp["ref_blend"] = np.clip((sp["period"] - first_period) / max(n_periods - 1, 1), 0.0, 1.0)
    sp["drive_mode"] = DRIVE_TORQUE
    sp["drive_torque_Nm"] = 0.1
    sp["phase_index"] = 1
    return sp


def check_executor(make: Callable[[], Any], documents: TargetDocuments, *,
                   reference: Callable[[], Any] | None = None, n_periods: int = 200) -> None:
    """Check the executor that ``make()`` returns (a fresh one per call) against the interface.

    Raises
    ------
    AssertionError
        With the broken promise.
    """
    target = make()
    assert isinstance(target, TargetExecutor), f"{type(target).__name__} lacks the TargetExecutor members"
    target.configure(documents)
    assert target.next_period == 0 and target.fault is None, "configure() must start at period 0 without a fault"
    sp = conformance_setpoints(0, n_periods)
    out = target.run_block(sp)
    assert out.dtype == SAMPLE_DTYPE, "run_block() must return SAMPLE_DTYPE rows"
    assert out["period"].tolist() == list(range(n_periods)), "one sample row per period, in order"
    assert target.next_period == n_periods, "next_period must follow the periods run"
    assert np.all(out["drive_torque_Nm"] == 0.1) and np.all(out["phase_index"] == 1), "set-points must be applied"
    if reference is not None:
        ref = reference()
        ref.configure(documents)
        expected = ref.run_block(sp)
        for name in SAMPLE_DTYPE.names or ():
            assert np.array_equal(out[name], expected[name], equal_nan=True), f"field {name} differs from the in-process target"
    # a late block is refused and not applied
    try:
        target.run_block(conformance_setpoints(n_periods - 10, 20))
    except BlockError:
        pass
    else:  # pragma: no cover - the failure being checked
        raise AssertionError("a late set-point block must be refused with BlockError")
    assert target.next_period == n_periods, "a refused block must not advance the target"
    # underrun, then the safe state on request
    hold = target.run_hold(20)
    assert np.all(hold["status"] & STATUS_HOLD_FILL) and np.all(hold["drive_torque_Nm"] == 0.0), \
        "run_hold(): drive off, rows flagged STATUS_HOLD_FILL"
    target.enter_safe_state("conformance: host gone")
    assert target.fault == "conformance: host gone", "enter_safe_state() must keep its reason in fault"
    safe = target.run_hold(20)
    bound = float(documents.control["interlocks"]["safe_motor_torque_limit_Nm"])
    assert np.all(safe["status"] & STATUS_SAFE), "after enter_safe_state() every row is flagged STATUS_SAFE"
    assert np.all(np.abs(safe["motor_torque_Nm"]) <= bound), "safe state: motor torque within the safe bound"
    try:
        target.run_block(conformance_setpoints(target.next_period, 5))
    except BlockError:
        pass
    else:  # pragma: no cover
        raise AssertionError("a target in its safe state must refuse set-point blocks")
