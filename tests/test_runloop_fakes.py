"""A small fake rig with a fake target, and a trivial stream plan, for the run-loop and dataset tests.

No tests live here; the other ``test_runloop_*``/``test_dataset_*`` modules import these so they
do not depend on the simulator's schedule. The fake target implements the executor interface
(:class:`acquisition.target.executor.TargetExecutor`, checked by
:func:`acquisition.target.conformance.check_executor` in ``test_runloop_basic``); its "control"
is deliberately trivial, as these tests are about the host's loop, not the control layers:

* motor torque = the rig's ``motor_torque_Nm`` (a constant), drive torque = the set-point's
  ``drive_torque_Nm`` (``DRIVE_TORQUE``; 0 otherwise);
* motor velocity = ``motor_gain_rad_per_s_per_Nm`` · motor torque (a heavily damped motor);
* flywheel acceleration = drive torque / ``flywheel_inertia_kg_m2``, no friction;
* load angle = 0.3 · flywheel angle (a fixed ratio).

Faults of the target are injected from a given run time on (``faults`` dict; keys below).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dhcvt.acquisition.plan import RigInfo
from dhcvt.acquisition.rig import EncoderSpec, RigCommand
from dhcvt.acquisition.target.blocks import (
    DRIVE_TORQUE,
    SAMPLE_DTYPE,
    STATUS_HOLD_FILL,
    STATUS_SAFE,
    BlockError,
    check_setpoint_block,
    sample_block,
    setpoint_block,
)
from dhcvt.acquisition.target.executor import TargetDocuments

#: The truth channels the fake target fills (names of the simulator's list).
FAKE_TRUTH = ("sphere_angle_rad", "flywheel_velocity_rad_per_s")


@dataclass(frozen=True)
class FakeReconfiguration:
    motor_torque_limit_Nm: float = 0.5


@dataclass(frozen=True)
class FakeParams:
    max_flywheel_speed_rad_per_s: float = 100.0
    drive_torque_limit_Nm: float = 1.0
    reconfiguration: FakeReconfiguration = field(default_factory=FakeReconfiguration)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def fake_documents(period_s: float = 0.001) -> TargetDocuments:
    """A control document the fake target accepts (it reads the period and the safe torque only)."""
    return TargetDocuments({"format": "dhcvt-target-control", "version": 1, "period_s": period_s,
                            "interlocks": {"safe_motor_torque_limit_Nm": 0.1}})


class FakeTarget:
    """The executor interface over the fake rig's toy dynamics (module docstring).

    Fault keys (value: run time in s from which the fault is active): ``trip`` (the target trips
    its own interlock ``end_stop`` at that period), ``motor_torque`` (the target applies
    ``fault_value`` N·m instead: a target that breaks its limit), ``nan_torque``, ``skip_period``
    (one period missing from the samples), ``freeze_motor_counts``, ``freeze_flywheel_counts``,
    ``raise_in_run_block`` (the link to the target fails).
    """

    truth_channels = FAKE_TRUTH

    def __init__(self, rig: FakeRig) -> None:
        self.rig = rig
        self.period_origin = 0
        self._next = 0
        self._fault: str | None = None
        self._configured = False
        self._skipped = False
        self._frozen: dict[str, int] = {}
        self.blocks = 0

    @property
    def period_s(self) -> float:
        return self.rig.control_period_s

    @property
    def next_period(self) -> int:
        return self._next

    @property
    def fault(self) -> str | None:
        return self._fault

    def configure(self, documents: TargetDocuments) -> None:
        self.documents = documents
        self._next = 0
        self._fault = None
        self._configured = True

    def _active(self, key: str, t_s: float) -> bool:
        faults = self.rig.faults
        return key in faults and t_s >= faults[key] - 1e-12

    def _counts(self, name: str, angle_rad: float) -> int:
        spec = self.rig.encoders[name]
        return int(math.floor(angle_rad * spec.counts_per_rev / (2 * math.pi))) % (1 << spec.counter_bits)

    def _frozen_or(self, key: str, name: str, counts: int, t_s: float) -> int:
        if not self._active(key, t_s):
            return counts
        return self._frozen.setdefault(name, counts)

    def _run(self, setpoints: np.ndarray | None, n: int, safe: bool) -> np.ndarray:
        rig = self.rig
        dt = self.period_s
        out = sample_block(n)
        rows = 0
        for i in range(n):
            k = self._next
            t_s = k * dt
            if self._active("raise_in_run_block", t_s):
                raise RuntimeError("fake target: connection lost")
            if self._active("skip_period", t_s) and not self._skipped:
                self._skipped = True
                self._next += 1
                k, t_s = self._next, self._next * dt
            row = out[rows]
            row["period"] = k
            row["motor_counts"] = self._frozen_or("freeze_motor_counts", "motor",
                                                  self._counts("motor", rig.motor_angle_rad), t_s)
            row["flywheel_counts"] = self._frozen_or("freeze_flywheel_counts", "flywheel",
                                                     self._counts("flywheel", rig.flywheel_angle_rad), t_s)
            row["load_counts"] = self._counts("load", 0.3 * rig.flywheel_angle_rad)
            row["truth_sphere_angle_rad"] = rig.motor_angle_rad / 201.57
            row["truth_flywheel_velocity_rad_per_s"] = rig.flywheel_speed_rad_per_s
            motor, drive = rig.motor_torque_Nm, 0.0
            if setpoints is not None:
                sp = setpoints[i]
                row["phase_index"], row["control_mode"] = sp["phase_index"], sp["control_mode"]
                row["drive_mode"] = sp["drive_mode"]
                if int(sp["drive_mode"]) == DRIVE_TORQUE:
                    drive = float(sp["drive_torque_Nm"])
            else:
                row["status"] = STATUS_HOLD_FILL
            if self._active("motor_torque", t_s):
                motor = rig.fault_value
            if self._active("nan_torque", t_s):
                motor = math.nan
            if safe or self._fault is not None:
                motor, drive = 0.0, 0.0
                row["status"] |= STATUS_SAFE
            row["motor_torque_Nm"], row["drive_torque_Nm"] = motor, drive
            rig.write(RigCommand(motor if math.isfinite(motor) else 0.0, drive))  # the amplifier drops NaN
            rig.advance()
            self._next += 1
            rows += 1
            if self._fault is None and self._active("trip", t_s):
                self._fault = f"interlock end_stop: fake end stop at period {k}"
                break
        return out[:rows]

    def run_block(self, setpoints: np.ndarray) -> np.ndarray:
        if not self._configured:
            raise BlockError("fake target: not configured")
        if self._fault is not None:
            raise BlockError(f"fake target: in its safe state ({self._fault})")
        block = check_setpoint_block(setpoints, self._next)
        self.blocks += 1
        return self._run(block, block.shape[0], safe=False)

    def run_hold(self, n_periods: int) -> np.ndarray:
        samples = self._run(None, int(n_periods), safe=self._fault is not None)
        samples["drive_torque_Nm"] = 0.0
        return samples

    def enter_safe_state(self, reason: str) -> None:
        self._fault = self._fault or reason
        self.rig.target_safe_reasons.append(reason)


class FakeRig:
    """Rig description (period, encoders, parameters) that provides a :class:`FakeTarget`.

    ``faults`` (key: run time in s) are the target's (:class:`FakeTarget`); ``fault_value`` is
    the torque of the ``motor_torque`` fault.
    """

    def __init__(
        self,
        *,
        period_s: float = 0.001,
        faults: dict[str, float] | None = None,
        fault_value: float = 0.0,
        motor_torque_Nm: float = 0.0,
        flywheel_speed0_rad_per_s: float = 0.0,
        flywheel_bits: int = 32,
        watch_dir: Path | None = None,
        params: FakeParams | None = None,
        seed: int = 0,
    ) -> None:
        self._period_s = period_s
        self._encoders = {
            "flywheel": EncoderSpec(2000, flywheel_bits),
            "load": EncoderSpec(2000, 32),
            "motor": EncoderSpec(2000, 32),
        }
        self._params = params if params is not None else FakeParams()
        self.faults = dict(faults or {})
        self.fault_value = fault_value
        self.motor_torque_Nm = motor_torque_Nm
        self.motor_gain_rad_per_s_per_Nm = 500.0
        self.flywheel_inertia_kg_m2 = 0.01
        self.motor_angle_rad = 0.0
        self.flywheel_angle_rad = 0.0
        self.flywheel_speed_rad_per_s = flywheel_speed0_rad_per_s
        self.command = RigCommand()
        self.commands: list[RigCommand] = []
        self.safe_state_calls = 0
        self.target_safe_reasons: list[str] = []
        self.meta_status_at_safe_state: str | None = None
        self.watch_dir = watch_dir
        self.seed = seed

    @property
    def control_period_s(self) -> float:
        return self._period_s

    @property
    def encoders(self) -> dict[str, EncoderSpec]:
        return self._encoders

    @property
    def parameters(self) -> FakeParams:
        return self._params

    def target(self) -> FakeTarget:
        return FakeTarget(self)

    def write(self, command: RigCommand) -> None:
        self.command = command
        self.commands.append(command)

    def advance(self) -> None:
        dt = self._period_s
        self.motor_angle_rad += self.motor_gain_rad_per_s_per_Nm * self.command.motor_torque_Nm * dt
        self.flywheel_speed_rad_per_s += self.command.drive_torque_Nm / self.flywheel_inertia_kg_m2 * dt
        self.flywheel_angle_rad += self.flywheel_speed_rad_per_s * dt

    def enter_safe_state(self) -> None:
        self.safe_state_calls += 1
        self.command = RigCommand(0.0, 0.0)
        if self.watch_dir is not None and (self.watch_dir / "meta.json").exists():
            self.meta_status_at_safe_state = json.loads((self.watch_dir / "meta.json").read_text())["status"]

    def describe(self) -> dict[str, Any]:
        return {"backend": "fake", "seed": self.seed, "parameters": self._params.to_dict()}


class ConstantPlan:
    """A stream plan: a constant drive torque; optional scripted misbehaviour at a run time.

    ``misbehave``: ``(t_s, kind)`` with kind ``'nan_logged'`` (an infinite logged value),
    ``'raise'``, ``'interrupt'`` (in :meth:`observe` of the block holding ``t_s``) or ``'done'``
    (the plan ends at that period). ``on_block(samples)`` is called for every sample block.
    """

    name = "constant"
    reactive = True

    def __init__(
        self,
        *,
        duration_s: float = 0.5,
        drive_torque_Nm: float = 0.0,
        misbehave: tuple[float, str] | None = None,
        on_block: Any = None,
    ) -> None:
        self._duration_s = duration_s
        self.drive_torque_Nm = drive_torque_Nm
        self.misbehave = misbehave
        self.on_block = on_block
        self.end_period = -1

    def parameters(self) -> dict[str, Any]:
        return {"duration_s": self._duration_s, "drive_torque_Nm": self.drive_torque_Nm}

    def duration_s(self) -> float:
        return self._duration_s

    def command_columns(self) -> tuple[str, ...]:
        return ("motor_torque_Nm", "drive_torque_cmd_Nm", "ratio_desired")

    def start(self, rig: RigInfo) -> None:
        self.dt_s = float(rig.control_period_s)

    def _misbehave_period(self, kind: str) -> int | None:
        if self.misbehave is None or self.misbehave[1] != kind:
            return None
        return int(round(self.misbehave[0] / self.dt_s))

    def begin(self, rig: RigInfo, interlock_limits: Any = None) -> TargetDocuments:
        self.start(rig)
        self.end_period = int(round(self._duration_s / self.dt_s))
        done = self._misbehave_period("done")
        if done is not None:
            self.end_period = min(self.end_period, done)
        return fake_documents(self.dt_s)

    def setpoints(self, first_period: int, n_periods: int) -> np.ndarray:
        block = setpoint_block(first_period, n_periods)
        block["drive_mode"] = DRIVE_TORQUE
        block["drive_torque_Nm"] = self.drive_torque_Nm
        return block

    def observe(self, samples: np.ndarray) -> None:
        if self.on_block is not None:
            self.on_block(samples)
        for kind, error in (("raise", ZeroDivisionError("plan bug")), ("interrupt", KeyboardInterrupt())):
            k = self._misbehave_period(kind)
            if k is not None and samples.shape[0] and int(samples["period"][-1]) >= k:
                raise error

    def logged(self, setpoints: np.ndarray, samples: np.ndarray) -> list[np.ndarray]:
        ratio = np.zeros(samples.shape[0])
        k = self._misbehave_period("nan_logged")
        if k is not None:
            ratio[samples["period"] >= k] = math.inf
        return [samples["motor_torque_Nm"], setpoints["drive_torque_Nm"], ratio]


__all__ = ["SAMPLE_DTYPE", "ConstantPlan", "FakeParams", "FakeRig", "FakeTarget", "fake_documents"]
