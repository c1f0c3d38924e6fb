"""The experiment-plan interface: what the run loop streams to the target at block rate.

A plan says what the control layers on the target should follow (:class:`StreamPlan`): it makes
set-point blocks ahead, keyed by target period, reacts to the sample blocks the target returns,
and names its logged command channels (``motor_angle_cmd_rad``, ``ratio_desired``, ...). The
control itself runs on the target every period. Plans run unchanged on the simulator and on
hardware.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, runtime_checkable

from dhcvt.acquisition.rig import EncoderSpec


@dataclass(frozen=True)
class RigInfo:
    """What a plan may know about the rig before it starts."""

    control_period_s: float
    encoders: Mapping[str, EncoderSpec]
    parameters: Any


@runtime_checkable
class Plan(Protocol):
    """A documented, parameterised experiment."""

    name: ClassVar[str]

    def parameters(self) -> dict[str, Any]:
        """The plan's parameters as given (JSON-serialisable), for the dataset metadata."""
        ...

    def duration_s(self) -> float:
        """Planned run time in s (the plan may finish earlier by returning ``done``)."""
        ...

    def command_columns(self) -> tuple[str, ...]:
        """Names (with units) of the command channels logged each period."""
        ...

    def start(self, rig: RigInfo) -> None:
        """Reset internal state before the first period."""
        ...


@runtime_checkable
class StreamPlan(Plan, Protocol):
    """A plan as a set-point stream: what the target should follow, made ahead, block by block.

    The control layers run on the target every period (``acquisition.target``); the host calls
    these at block rate only (``acquisition.target.host.stream_plan``)::

        documents = plan.begin(rig_info, interlock_limits)   # TargetDocuments for the target
        setpoints = plan.setpoints(first_period, n)           # SETPOINT_DTYPE rows, in period order
        plan.observe(samples)                                 # SAMPLE_DTYPE rows, in period order
        columns = plan.logged(setpoints, samples)             # command_columns() for the dataset
        plan.end_period                                       # last period to log (may decrease)

    ``setpoints`` may run ahead of ``observe`` by any look-ahead: a plan that reacts to
    measurements applies its decision from the first period it has not made yet.
    """

    end_period: int

    def begin(self, rig: RigInfo, interlock_limits: Any = None) -> Any:
        """Reset; return the ``TargetDocuments`` (control, compensator, friction)."""
        ...

    def setpoints(self, first_period: int, n_periods: int) -> Any:
        """The next block of set-points."""
        ...

    def observe(self, samples: Any) -> None:
        """React to a block of samples."""
        ...

    def logged(self, setpoints: Any, samples: Any) -> list[Any]:
        """The logged command columns of a block (arrays, ``command_columns()`` order)."""
        ...
