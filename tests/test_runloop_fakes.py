"""A small fake rig and trivial plans for the run-loop, interlock and dataset tests.

No tests live here; the other ``test_runloop_*``/``test_dataset_*`` modules import these so they
do not depend on the simulator's schedule. The fake's dynamics are deliberately simple:

* motor velocity = ``motor_gain_rad_per_s_per_Nm`` · motor torque (a heavily damped motor);
* flywheel acceleration = drive torque / ``flywheel_inertia_kg_m2``, no friction;
* load angle = 0.3 · flywheel angle (a fixed ratio).

Faults are injected from a given run time on (``faults`` dict; keys below).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from dhcvt.acquisition.plan import PlanStep, RigInfo
from dhcvt.acquisition.rig import EncoderSpec, RigCommand, RigSample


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


class FakeRig:
    """Rig protocol implementation with injectable faults.

    Fault keys (value: run time in s from which the fault is active):
    ``freeze_time``, ``skip_time`` (t jumps by 10 periods once), ``freeze_motor_counts``,
    ``freeze_flywheel_counts``,
    ``nan_truth``, ``none_sample``, ``drop_truth_key``, ``raise_in_read``.
    """

    def __init__(
        self,
        *,
        period_s: float = 0.001,
        faults: dict[str, float] | None = None,
        flywheel_speed0_rad_per_s: float = 0.0,
        motor_angle0_rad: float = 0.0,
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
        self.motor_gain_rad_per_s_per_Nm = 500.0
        self.flywheel_inertia_kg_m2 = 0.01
        self.t_s = 0.0
        self.motor_angle_rad = motor_angle0_rad
        self.flywheel_angle_rad = 0.0
        self.flywheel_speed_rad_per_s = flywheel_speed0_rad_per_s
        self.command = RigCommand()
        self.commands: list[RigCommand] = []
        self.safe_state_calls = 0
        self.meta_status_at_safe_state: str | None = None
        self.watch_dir = watch_dir
        self.closed = False
        self.seed = seed
        self._frozen_motor_counts: int | None = None
        self._frozen_flywheel_counts: int | None = None
        self._skipped = False

    # protocol -------------------------------------------------------------------------------
    @property
    def control_period_s(self) -> float:
        return self._period_s

    @property
    def encoders(self):
        return self._encoders

    @property
    def parameters(self) -> FakeParams:
        return self._params

    def _active(self, key: str) -> bool:
        return key in self.faults and self.t_s >= self.faults[key] - 1e-12

    def _counts(self, name: str, angle_rad: float) -> int:
        spec = self._encoders[name]
        return int(math.floor(angle_rad * spec.counts_per_rev / (2 * math.pi))) % (1 << spec.counter_bits)

    def read(self) -> RigSample | None:
        if self._active("raise_in_read"):
            raise RuntimeError("fake rig: connection lost")
        if self._active("none_sample"):
            return None
        motor_counts = self._counts("motor", self.motor_angle_rad)
        if self._active("freeze_motor_counts"):
            if self._frozen_motor_counts is None:
                self._frozen_motor_counts = motor_counts
            motor_counts = self._frozen_motor_counts
        flywheel_counts = self._counts("flywheel", self.flywheel_angle_rad)
        if self._active("freeze_flywheel_counts"):
            if self._frozen_flywheel_counts is None:
                self._frozen_flywheel_counts = flywheel_counts
            flywheel_counts = self._frozen_flywheel_counts
        truth = {
            "motor_angle_rad": self.motor_angle_rad,
            "flywheel_velocity_rad_per_s": self.flywheel_speed_rad_per_s,
        }
        if self._active("nan_truth"):
            truth["motor_angle_rad"] = math.nan
        if self._active("drop_truth_key"):
            del truth["motor_angle_rad"]
        return RigSample(
            t_s=self.t_s,
            flywheel_counts=flywheel_counts,
            load_counts=self._counts("load", 0.3 * self.flywheel_angle_rad),
            motor_counts=motor_counts,
            truth=truth,
        )

    def write(self, command: RigCommand) -> None:
        self.command = command
        self.commands.append(command)

    def advance(self) -> None:
        dt = self._period_s
        self.motor_angle_rad += self.motor_gain_rad_per_s_per_Nm * self.command.motor_torque_Nm * dt
        self.flywheel_speed_rad_per_s += self.command.drive_torque_Nm / self.flywheel_inertia_kg_m2 * dt
        self.flywheel_angle_rad += self.flywheel_speed_rad_per_s * dt
        if self._active("freeze_time"):
            return
        if self._active("skip_time") and not self._skipped:
            self._skipped = True
            self.t_s += 10 * dt
            return
        self.t_s = round(self.t_s + dt, 12)

    def enter_safe_state(self) -> None:
        self.safe_state_calls += 1
        self.command = RigCommand(0.0, 0.0)
        if self.watch_dir is not None and (self.watch_dir / "meta.json").exists():
            self.meta_status_at_safe_state = json.loads((self.watch_dir / "meta.json").read_text())["status"]

    def describe(self) -> dict[str, Any]:
        return {"backend": "fake", "seed": self.seed, "parameters": self._params.to_dict()}

    def close(self) -> None:
        self.closed = True


class ConstantPlan:
    """Constant torques; optional scripted misbehaviour at a run time.

    ``misbehave``: ``(t_s, kind)`` with kind ``'motor_torque'`` (command ``value``),
    ``'nan_torque'``, ``'nan_logged'``, ``'raise'``, ``'interrupt'``, ``'done'``.
    """

    name = "constant"

    def __init__(
        self,
        *,
        duration_s: float = 0.5,
        motor_torque_Nm: float = 0.0,
        drive_torque_Nm: float = 0.0,
        misbehave: tuple[float, str] | None = None,
        value: float = 0.0,
        on_step: Any = None,
    ) -> None:
        self._duration_s = duration_s
        self.motor_torque_Nm = motor_torque_Nm
        self.drive_torque_Nm = drive_torque_Nm
        self.misbehave = misbehave
        self.value = value
        self.on_step = on_step
        self.started = False

    def parameters(self) -> dict[str, Any]:
        return {"duration_s": self._duration_s, "motor_torque_Nm": self.motor_torque_Nm,
                "drive_torque_Nm": self.drive_torque_Nm}

    def duration_s(self) -> float:
        return self._duration_s

    def command_columns(self) -> tuple[str, ...]:
        return ("motor_torque_cmd_Nm", "drive_torque_Nm", "ratio_desired")

    def start(self, rig: RigInfo) -> None:
        self.started = True

    def step(self, sample: RigSample) -> PlanStep:
        if self.on_step is not None:
            self.on_step(sample)
        motor, drive, logged_extra, done = self.motor_torque_Nm, self.drive_torque_Nm, 0.0, False
        if self.misbehave is not None and sample.t_s >= self.misbehave[0] - 1e-12:
            kind = self.misbehave[1]
            if kind == "motor_torque":
                motor = self.value
            elif kind == "nan_torque":
                motor = math.nan
            elif kind == "nan_logged":
                logged_extra = math.inf
            elif kind == "raise":
                raise ZeroDivisionError("plan bug")
            elif kind == "interrupt":
                raise KeyboardInterrupt
            elif kind == "done":
                done = True
        command = RigCommand(motor_torque_Nm=motor, drive_torque_Nm=drive)
        return PlanStep(command=command, logged=(motor, drive, logged_extra), done=done)
