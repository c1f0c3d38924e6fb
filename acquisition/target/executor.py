"""The target executor: the control layers running beside the rig, one block of periods per call.

A target executor is what runs on the real-time side (an embedded controller, ``dhcvt serve-sim``,
or in-process for ``--backend sim``). It is given its documents once, then advances the rig by
whole blocks of control periods, applying the host's set-points (:mod:`acquisition.target.blocks`)
and returning what it measured and did::

    executor.configure(documents)                 # control parameters, compensator, friction
    samples = executor.run_block(setpoints)       # many periods per call, on the target's clock
    ...
    executor.enter_safe_state("host gone")        # motor holds position (bounded torque), drive off

Interface (:class:`TargetExecutor`; names are stable, the transport is written against them)
-------------------------------------------------------------------------------------------
``period_s``
    Control period of the target, s.
``next_period``
    The period the next set-point block must start at (0 after :meth:`configure`).
``configure(documents)``
    Validate and load a :class:`TargetDocuments`; resets the period counter and every control
    state. An invalid document raises :class:`~acquisition.target.blocks.BlockError` naming it
    (and leaves the executor unconfigured, in its safe state).
``run_block(setpoints) -> samples``
    Apply a block of set-points (:data:`~acquisition.target.blocks.SETPOINT_DTYPE`, consecutive
    periods from ``next_period``) and return one sample row per period executed
    (:data:`~acquisition.target.blocks.SAMPLE_DTYPE`). A block that does not start at
    ``next_period`` (late, early) is refused with ``BlockError`` and not applied. If a target-side
    interlock trips inside the block, the target enters its safe state at that period, the block
    ends there (the samples up to and including the tripping period are returned) and
    :attr:`fault` holds the reason; later blocks are refused until :meth:`configure` again.
``run_hold(n_periods) -> samples``
    Advance ``n_periods`` with no set-point from the host (buffer underrun): ``MODE_HOLD`` (the
    motor held at the angle it has when the hold begins) with the drive off, every row flagged
    ``STATUS_HOLD_FILL``. The transport decides when an underrun becomes the safe state (its
    watchdog) and calls :meth:`enter_safe_state`.
``enter_safe_state(reason)``
    Enter the safe state now (never raises): drive torque off, the motor holds the angle it has
    with its torque bounded by the control document's ``safe_motor_torque_limit_Nm``. The
    reason is kept in :attr:`fault`. Subsequent :meth:`run_hold` calls keep the rig there.
``truth_channels`` (optional)
    Names (without ``truth_``) of the truth fields the target fills; a simulator target gives
    :data:`~acquisition.target.blocks.TRUTH_FIELDS`, hardware none (the fields stay NaN).
``fault``
    None, or the text of the fault that put the target in its safe state
    (``"interlock end_stop: ..."``, ``"interlock overspeed: ..."``, ``"interlock non_finite: ..."``,
    or the reason given to :meth:`enter_safe_state`).

Implementations: :class:`acquisition.target.sim_target.SimTarget` (the simulator's physics and the
compiled control step in one compiled call per block; or the plain-Python reference step when a
plugged-in object cannot be compiled).

Reactive plans
--------------
A plan that must react to measurements (a spin-down waiting for the flywheel to slow, the staircase
waiting for a settled ratio) does it on the host at block rate: it reads the sample blocks, decides,
and sends the next set-point blocks. Nothing on the host runs per period. The reactions therefore
lag by at most the look-ahead; the control itself (every period, on the target) does not.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from dhcvt.acquisition.target.blocks import BlockError

#: Format name and version of the control parameter document.
CONTROL_DOCUMENT_FORMAT = "dhcvt-target-control"
CONTROL_DOCUMENT_VERSION = 1


def _freeze(doc: Any) -> Any:
    """A JSON round trip (a plain, detached copy; raises for what JSON cannot hold)."""
    return json.loads(json.dumps(doc, allow_nan=False))


@dataclass(frozen=True)
class TargetDocuments:
    """What the target is given before a run (UPLOAD carries each as a JSON document).

    Parameters
    ----------
    control : Mapping
        The control parameter document (:func:`acquisition.target.documents.control_document`):
        period, encoders, kinematics, gains of the servo / torque abstraction / ratio controller /
        drill, limits and interlocks.
    compensator : Mapping | None
        The compensator JSON document of ``dhcvt fit hysteresis`` (motor angle ↦ sphere angle
        model and its inverse); None: the nominal map only.
    friction : Mapping | None
        The friction JSON document of ``dhcvt fit friction`` (sections ``input``, ``output``); None:
        no input-motor friction feed-forward.
    objects : Mapping
        In-process only, never sent: plugged-in objects (``compensator``, ``input_friction``,
        ``output_friction``) that replace what the documents would build, e.g. a test's own
        compensator model. A target given only the documents (:meth:`to_dict`) builds the same
        layers from them whenever the objects are the package's own kinds.
    """

    control: Mapping[str, Any]
    compensator: Mapping[str, Any] | None = None
    friction: Mapping[str, Any] | None = None
    objects: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("control", "compensator", "friction"):
            value = getattr(self, name)
            if value is None and name != "control":
                continue
            if not isinstance(value, Mapping):
                raise BlockError(f"TargetDocuments.{name}: expected a JSON object (mapping), got {type(value).__name__}")
            try:
                object.__setattr__(self, name, _freeze(value))
            except (TypeError, ValueError) as exc:
                raise BlockError(f"TargetDocuments.{name}: not a finite JSON document ({exc})") from None
        control = self.control
        if control.get("format") != CONTROL_DOCUMENT_FORMAT or control.get("version") != CONTROL_DOCUMENT_VERSION:
            raise BlockError(
                f"TargetDocuments.control: expected format {CONTROL_DOCUMENT_FORMAT!r} version "
                f"{CONTROL_DOCUMENT_VERSION}, got {control.get('format')!r} version {control.get('version')!r}"
            )
        period = control.get("period_s")
        if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
            raise BlockError(f"TargetDocuments.control: period_s must be finite and > 0, got {period!r}")

    def to_dict(self) -> dict[str, Any]:
        return {"control": self.control, "compensator": self.compensator, "friction": self.friction}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TargetDocuments:
        return cls(control=d["control"], compensator=d.get("compensator"), friction=d.get("friction"))


@runtime_checkable
class TargetExecutor(Protocol):
    """What every target provides (module docstring)."""

    @property
    def period_s(self) -> float:
        """Control period, s."""
        ...

    @property
    def next_period(self) -> int:
        """The period the next set-point block must start at."""
        ...

    @property
    def fault(self) -> str | None:
        """Why the target is in its safe state (None while it runs normally)."""
        ...

    def configure(self, documents: TargetDocuments) -> None:
        """Load the documents; reset the period counter and all control state."""
        ...

    def run_block(self, setpoints: np.ndarray) -> np.ndarray:
        """Apply a set-point block; one sample row per period executed."""
        ...

    def run_hold(self, n_periods: int) -> np.ndarray:
        """Advance without set-points (underrun): hold the motor, drive off."""
        ...

    def enter_safe_state(self, reason: str) -> None:
        """Safe state now (drive off, motor holds with bounded torque); never raises."""
        ...
