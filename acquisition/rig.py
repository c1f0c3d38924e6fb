"""The rig interface: the one small protocol that the simulator and the hardware client implement.

Experiment plans and the run loop talk only to this protocol. One control period is::

    sample = rig.read()          # sensors at the start of the period
    rig.write(RigCommand(...))   # actuator commands held for the period (zero-order hold)
    rig.advance()                # let one control period of time pass

Sign and unit conventions
-------------------------
* ``motor_torque_Nm`` is the reconfiguration motor torque *at the motor shaft* (before the
  1:35 gearbox); positive increases the motor angle and so the sphere angle and the ratio.
* ``drive_torque_Nm`` is the input torque *at the flywheel shaft* (hand drill or input motor);
  positive accelerates the flywheel in its positive direction.
* Encoder counters are raw, unsigned, and wrap modulo ``2**counter_bits``; positive counts follow
  the positive angle. Angles come from counts by ``2π·counts/counts_per_rev`` after unwrapping.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

ENCODER_NAMES = ("flywheel", "load", "motor")

#: What the simulator records beyond the sensors (``truth_`` + name in datasets and sample rows;
#: SI units in each name). A real rig reports none of them.
SIMULATOR_TRUTH_CHANNELS = (
    "sphere_angle_rad",
    "sphere_velocity_rad_per_s",
    "ratio",
    "flywheel_angle_rad",
    "flywheel_velocity_rad_per_s",
    "load_angle_rad",
    "load_velocity_rad_per_s",
    "fixed_hemisphere_velocity_rad_per_s",
    "motor_angle_rad",
    "motor_velocity_rad_per_s",
    "motor_torque_applied_Nm",
    "drive_torque_applied_Nm",
    "input_friction_torque_Nm",
    "output_friction_torque_Nm",
    "contact_friction_torque_Nm",
    "transmission_torque_Nm",
    "kinetic_energy_J",
    "spring_energy_J",
    "dissipated_energy_J",
    "drive_work_J",
)


@dataclass(frozen=True)
class EncoderSpec:
    """One quadrature encoder as the controller sees it.

    Parameters
    ----------
    counts_per_rev : int
        Counts per revolution after quadrature decoding (load encoder: 2000, report B.2).
    counter_bits : int
        Width of the hardware counter; raw counts wrap modulo ``2**counter_bits``.
    """

    counts_per_rev: int
    counter_bits: int = 32

    def __post_init__(self) -> None:
        if not (isinstance(self.counts_per_rev, int) and self.counts_per_rev > 0):
            raise ValueError(f"EncoderSpec.counts_per_rev must be a positive int, got {self.counts_per_rev!r}")
        if not (isinstance(self.counter_bits, int) and 8 <= self.counter_bits <= 64):
            raise ValueError(f"EncoderSpec.counter_bits must be an int in [8, 64], got {self.counter_bits!r}")


@dataclass(frozen=True)
class RigCommand:
    """Actuator commands for one control period (held constant over it)."""

    motor_torque_Nm: float = 0.0
    drive_torque_Nm: float = 0.0


@dataclass(frozen=True)
class RigSample:
    """Sensor readings at the start of a control period.

    ``truth`` holds what only a simulator knows (true sphere angle, true velocities, ...), keyed
    by the channel name *without* the ``truth_`` prefix, with units in the name. It is empty on
    hardware. Controllers and identification never read it; it is logged for checks.
    """

    t_s: float
    flywheel_counts: int
    load_counts: int
    motor_counts: int
    truth: Mapping[str, float] = field(default_factory=dict)


SAFE_COMMAND = RigCommand(motor_torque_Nm=0.0, drive_torque_Nm=0.0)


@runtime_checkable
class Rig(Protocol):
    """What every rig backend provides (simulator, remote real-time target)."""

    @property
    def control_period_s(self) -> float:
        """Length of one control period in s (1 kHz: 0.001)."""
        ...

    @property
    def encoders(self) -> Mapping[str, EncoderSpec]:
        """Encoders by name: ``'flywheel'``, ``'load'``, ``'motor'``."""
        ...

    @property
    def parameters(self) -> Any:
        """The rig's nominal parameters (an ``acquisition.rig_params.RigParams``)."""
        ...

    def read(self) -> RigSample:
        """Sensor sample at the start of the current period."""
        ...

    def write(self, command: RigCommand) -> None:
        """Set the actuator commands for the current period."""
        ...

    def advance(self) -> None:
        """Let one control period pass (the simulator integrates; hardware waits for the tick)."""
        ...

    def enter_safe_state(self) -> None:
        """Drive off, reconfiguration motor unpowered; must not raise."""
        ...

    def describe(self) -> dict[str, Any]:
        """Backend name, identity, seed and full parameters, for the dataset metadata."""
        ...

    def close(self) -> None:
        """Release the backend."""
        ...
