"""Safety interlocks: the limits, and the host's checks of the target's sample blocks.

Each check raises :class:`~acquisition.errors.InterlockTripped` with a reason that starts with
the interlock's name (``"interlock <name>: ..."``), one of :data:`INTERLOCK_NAMES`:

``end_stop``
    The sphere angle estimated from the motor encoder through the *nominal* kinematics
    (rigid, backlash-free reduction φ = φ₀ + θ_m/201.57, appendix A.2; ratio eq. 5.1) left the
    mechanical range [φ_min, φ_max] (15°…65° by default, report §5.2: r ∈ [−3.5, 3.5]). The
    real sphere lags the estimate by the hysteresis (≈1.8°), so the limits are where the
    *estimate* must stay; pass tighter ones to stop earlier.
``overspeed``
    Flywheel speed, estimated by a finite difference of its counter over a short window,
    above ``max_flywheel_speed_rad_per_s``.
``torque_limit``
    A commanded reconfiguration motor torque above ``motor_torque_limit_Nm`` in magnitude
    (or a drive torque above ``drive_torque_limit_Nm`` when one is set).
``watchdog``
    Stale or missing sensor data: a missing sample or counter, time not advancing, a gap of
    more than ``max_time_gap_periods`` control periods (samples missed), or a counter frozen
    for ``frozen_counter_timeout_s`` while its actuator is commanded to move, i.e. a torque
    of at least ``frozen_torque_fraction`` of its limit (motor counter: motor torque limit;
    flywheel counter: drive torque limit, when one is set).
``non_finite``
    A NaN or infinite time, truth value, command or logged value.

End stop, overspeed and non-finite commands are tripped by the target within the period (the
control step, :mod:`acquisition.target.reference`, with the limits of its control document); the
host checks each sample block it receives (:class:`BlockInterlocks`: period counter, torque
limit, non-finite, frozen counters). The safe state that follows a trip is the target's, then the
rig's (:meth:`acquisition.rig.Rig.enter_safe_state`): drive torque off and the reconfiguration
motor holding or unpowered.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from dhcvt.acquisition.errors import InterlockTripped, InvalidParameterError
from dhcvt.ident.kinematics import (
    FIXED_RATIO_DEFAULT,
    MOTOR_TO_SPHERE_REDUCTION_DEFAULT,
    PLANETARY_CONSTANT_DEFAULT,
    MotorToSphere,
    RatioMap,
)

INTERLOCK_NAMES = ("end_stop", "overspeed", "torque_limit", "watchdog", "non_finite")

SPHERE_ANGLE_MIN_DEFAULT_RAD = math.radians(15.0)
SPHERE_ANGLE_MAX_DEFAULT_RAD = math.radians(65.0)


@dataclass(frozen=True)
class InterlockLimits:
    """Limits of the safety interlocks (all SI, units in the names).

    Parameters
    ----------
    motor_torque_limit_Nm : float
        Largest reconfiguration motor torque magnitude that may be commanded, N·m at the motor.
    max_flywheel_speed_rad_per_s : float
        Flywheel overspeed limit, rad/s.
    sphere_angle_min_rad, sphere_angle_max_rad : float
        End stops of the sphere angle estimated from the motor encoder, rad (15°, 65°).
    planetary_constant, fixed_ratio : float
        X and r_fr of the ratio map (report eq. 5.1), used to report the ratio at a trip.
    motor_to_sphere_reduction : float
        Nominal motor angle per sphere angle (35·28.22/4.9, appendix A.2).
    sphere_angle_at_motor_zero_rad : float
        Sphere angle at motor counter 0 (homing position), rad.
    drive_torque_limit_Nm : float or None
        Largest drive torque magnitude, N·m; ``None`` for no check.
    max_time_gap_periods : float
        Largest allowed step of ``t_s`` between samples, in control periods (> 1).
    frozen_counter_timeout_s : float
        How long the motor counter may stay frozen while a large torque is commanded, s.
    frozen_torque_fraction : float
        "Commanded to move" means ``|torque| >= fraction·limit`` of that actuator; in (0, 1].
    speed_window_periods : int
        Window of the flywheel speed finite difference, control periods (≥ 1).
    """

    motor_torque_limit_Nm: float
    max_flywheel_speed_rad_per_s: float
    sphere_angle_min_rad: float = SPHERE_ANGLE_MIN_DEFAULT_RAD
    sphere_angle_max_rad: float = SPHERE_ANGLE_MAX_DEFAULT_RAD
    planetary_constant: float = PLANETARY_CONSTANT_DEFAULT
    fixed_ratio: float = FIXED_RATIO_DEFAULT
    motor_to_sphere_reduction: float = MOTOR_TO_SPHERE_REDUCTION_DEFAULT
    sphere_angle_at_motor_zero_rad: float = float(RatioMap().sphere_angle_rad(0.0))
    drive_torque_limit_Nm: float | None = None
    max_time_gap_periods: float = 2.5
    frozen_counter_timeout_s: float = 0.5
    frozen_torque_fraction: float = 0.8
    speed_window_periods: int = 10

    def __post_init__(self) -> None:
        positive = (
            "motor_torque_limit_Nm", "max_flywheel_speed_rad_per_s", "planetary_constant",
            "fixed_ratio", "motor_to_sphere_reduction", "frozen_counter_timeout_s",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidParameterError(f"InterlockLimits.{name} must be finite and > 0, got {value!r}")
        if not (0.0 < self.sphere_angle_min_rad < self.sphere_angle_max_rad < math.pi / 2):
            raise InvalidParameterError(
                "InterlockLimits: need 0 < sphere_angle_min_rad < sphere_angle_max_rad < π/2, got "
                f"{self.sphere_angle_min_rad!r}, {self.sphere_angle_max_rad!r}"
            )
        if not (0.0 < self.sphere_angle_at_motor_zero_rad < math.pi / 2):
            raise InvalidParameterError(
                "InterlockLimits.sphere_angle_at_motor_zero_rad must be in (0, π/2), got "
                f"{self.sphere_angle_at_motor_zero_rad!r}"
            )
        if self.drive_torque_limit_Nm is not None and not (
            math.isfinite(self.drive_torque_limit_Nm) and self.drive_torque_limit_Nm > 0
        ):
            raise InvalidParameterError(
                f"InterlockLimits.drive_torque_limit_Nm must be None or finite and > 0, got {self.drive_torque_limit_Nm!r}"
            )
        if not (math.isfinite(self.max_time_gap_periods) and self.max_time_gap_periods > 1):
            raise InvalidParameterError(
                f"InterlockLimits.max_time_gap_periods must be finite and > 1, got {self.max_time_gap_periods!r}"
            )
        if not (0.0 < self.frozen_torque_fraction <= 1.0):
            raise InvalidParameterError(
                f"InterlockLimits.frozen_torque_fraction must be in (0, 1], got {self.frozen_torque_fraction!r}"
            )
        if not (isinstance(self.speed_window_periods, int) and self.speed_window_periods >= 1):
            raise InvalidParameterError(
                f"InterlockLimits.speed_window_periods must be an int >= 1, got {self.speed_window_periods!r}"
            )

    @property
    def ratio_map(self) -> RatioMap:
        """The nominal ratio map (eq. 5.1)."""
        return RatioMap(self.planetary_constant, self.fixed_ratio)

    @property
    def motor_to_sphere(self) -> MotorToSphere:
        """The nominal motor → sphere reduction (appendix A.2)."""
        return MotorToSphere(self.motor_to_sphere_reduction, self.sphere_angle_at_motor_zero_rad)

    @classmethod
    def from_rig_params(cls, params: Any, **overrides: Any) -> InterlockLimits:
        """Limits from a rig parameter set (``acquisition.rig_params.RigParams``).

        Reads ``params.max_flywheel_speed_rad_per_s`` and
        ``params.reconfiguration.motor_torque_limit_Nm`` (required), and where present the end
        stops ``params.sphere_angle_min_rad``/``sphere_angle_max_rad``, the drive torque limit
        ``params.drive_torque_limit_Nm`` and the nominal kinematics ``params.ratio_map``
        (``RatioMap``) and ``params.motor_to_sphere`` (``MotorToSphere``). ``overrides``
        replace any field.
        """
        if params is None:
            raise InvalidParameterError("InterlockLimits.from_rig_params: params is None; expected rig parameters")
        values: dict[str, Any] = {}
        try:
            values["max_flywheel_speed_rad_per_s"] = float(params.max_flywheel_speed_rad_per_s)
        except AttributeError:
            if "max_flywheel_speed_rad_per_s" not in overrides:
                raise InvalidParameterError(
                    "rig parameters have no 'max_flywheel_speed_rad_per_s'; expected the overspeed limit"
                ) from None
        try:
            values["motor_torque_limit_Nm"] = float(params.reconfiguration.motor_torque_limit_Nm)
        except AttributeError:
            if "motor_torque_limit_Nm" not in overrides:
                raise InvalidParameterError(
                    "rig parameters have no 'reconfiguration.motor_torque_limit_Nm'; expected the motor torque limit"
                ) from None
        ratio_map = getattr(params, "ratio_map", None)
        motor_to_sphere = getattr(params, "motor_to_sphere", None)
        sources = {
            "sphere_angle_min_rad": (params, "sphere_angle_min_rad"),
            "sphere_angle_max_rad": (params, "sphere_angle_max_rad"),
            "drive_torque_limit_Nm": (params, "drive_torque_limit_Nm"),
            "planetary_constant": (ratio_map, "planetary_constant"),
            "fixed_ratio": (ratio_map, "fixed_ratio"),
            "motor_to_sphere_reduction": (motor_to_sphere, "reduction"),
            "sphere_angle_at_motor_zero_rad": (motor_to_sphere, "sphere_angle_at_motor_zero_rad"),
        }
        for name, (part, attr) in sources.items():
            value = getattr(part, attr, None) if part is not None else None
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                values[name] = float(value)
        values.update(overrides)
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of the limits (recorded in ``meta.json`` key ``interlock_limits``)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> InterlockLimits:
        """Inverse of :meth:`to_dict`; unknown keys are a ``TypeError``."""
        return cls(**dict(d))


__all__ = ["INTERLOCK_NAMES", "BlockInterlocks", "InterlockLimits", "check_sample_block"]


def check_sample_block(samples: Any, limits: InterlockLimits, expected_first_period: int,
                       logged: Sequence[Any] = (), logged_names: Sequence[str] = ()) -> None:
    """The host's interlocks on one sample block from a target (block rate).

    The target trips end stop, overspeed and non-finite commands itself, within the period
    (:mod:`acquisition.target.reference`); the host checks what it receives:

    * ``watchdog`` — the block does not continue the target's period counter (a missing
      sample: the counter is the only time base, not the host's receive time);
    * ``torque_limit`` — a motor (or drive) torque the target applied above the limit;
    * ``non_finite`` — a non-finite value in the samples or in the logged columns.

    Raises
    ------
    InterlockTripped
    """
    import numpy as np

    n = samples.shape[0]
    if n == 0:
        return
    periods = samples["period"]
    if int(periods[0]) != int(expected_first_period) or (n > 1 and not np.all(np.diff(periods) == 1)):
        gaps = np.nonzero(np.diff(np.concatenate([[expected_first_period - 1], periods])) != 1)[0]
        k = int(gaps[0])
        before = int(expected_first_period - 1) if k == 0 else int(periods[k - 1])
        raise InterlockTripped(
            f"interlock watchdog: sample missing: target period jumped from {before} to {int(periods[k])}"
        )
    motor = samples["motor_torque_Nm"]
    bad = np.nonzero(~(np.abs(motor) <= limits.motor_torque_limit_Nm * (1.0 + 1e-9)))[0]
    if bad.size and np.isfinite(motor[bad[0]]):
        k = int(bad[0])
        raise InterlockTripped(
            f"interlock torque_limit: motor torque {motor[k]:.6g} N·m above {limits.motor_torque_limit_Nm:.6g} N·m "
            f"at period {int(periods[k])}"
        )
    if limits.drive_torque_limit_Nm is not None:
        drive = samples["drive_torque_Nm"]
        bad = np.nonzero(np.abs(drive) > limits.drive_torque_limit_Nm * (1.0 + 1e-9))[0]
        if bad.size:
            k = int(bad[0])
            raise InterlockTripped(
                f"interlock torque_limit: drive torque {drive[k]:.6g} N·m above {limits.drive_torque_limit_Nm:.6g} "
                f"N·m at period {int(periods[k])}"
            )
    from dhcvt.acquisition.target.blocks import first_non_finite

    found = first_non_finite(samples, _checked_float_fields(samples.dtype))
    if found is not None:
        name, k = found
        raise InterlockTripped(
            f"interlock non_finite: {name} = {float(samples[name][k])!r} at period {int(periods[k])}")
    try:
        if logged_names and np.isfinite(np.asarray(logged, dtype=float)).all():
            return
    except ValueError:  # columns of different lengths: checked one by one below
        pass
    for name, column in zip(logged_names, logged, strict=True):
        column = np.asarray(column, dtype=float)
        if not np.all(np.isfinite(column)):
            k = int(np.nonzero(~np.isfinite(column))[0][0])
            raise InterlockTripped(f"interlock non_finite: {name} = {float(column[k])!r} at period {int(periods[k])}")


@functools.lru_cache(maxsize=8)
def _checked_float_fields(dtype: Any) -> tuple[str, ...]:
    """The float fields the non-finite check covers (not the ``truth_*``), in dtype order."""
    return tuple(name for name in dtype.names
                 if dtype.fields[name][0].kind == "f" and not name.startswith("truth_"))


class BlockInterlocks:
    """The host's interlocks on the sample blocks of one run, with the state they carry across blocks.

    Each :meth:`check` runs :func:`check_sample_block` (period counter, torque limit, non-finite)
    and the frozen-counter ``watchdog``: a counter that has not changed for
    ``frozen_counter_timeout_s`` while the torque of its actuator over those periods stayed at or
    above ``frozen_torque_fraction`` of its limit (motor counter: motor torque; flywheel counter:
    drive torque, when a drive torque limit is set) — a broken encoder or a blocked shaft.
    """

    def __init__(self, limits: InterlockLimits, control_period_s: float) -> None:
        self.limits = limits
        self.control_period_s = float(control_period_s)
        self.expected_period = 0
        lim = limits
        self._channels = [("motor", "motor_counts", "motor_torque_Nm", lim.frozen_torque_fraction * lim.motor_torque_limit_Nm)]
        if lim.drive_torque_limit_Nm is not None:
            self._channels.append(("flywheel", "flywheel_counts", "drive_torque_Nm",
                                   lim.frozen_torque_fraction * lim.drive_torque_limit_Nm))
        # per channel: (last counter, torque applied over the last period, period of the last
        # sample that was not frozen)
        self._state: dict[str, tuple[int | None, float, int]] = {c[0]: (None, 0.0, -1) for c in self._channels}

    def check(self, samples: Any, logged: Sequence[Any] = (), logged_names: Sequence[str] = ()) -> None:
        """Check one sample block (in period order); raises :class:`InterlockTripped`."""
        import numpy as np

        check_sample_block(samples, self.limits, self.expected_period, logged, logged_names)
        n = samples.shape[0]
        if n == 0:
            return
        periods = samples["period"].astype(np.int64)
        self.expected_period = int(periods[-1]) + 1
        timeout_periods = self.limits.frozen_counter_timeout_s / self.control_period_s
        for name, count_field, torque_field, push_Nm in self._channels:
            counts = samples[count_field]
            torque = samples[torque_field]
            last, last_torque, start = self._state[name]
            prev_counts = np.concatenate([[counts[0] if last is None else last], counts[:-1]])
            prev_torque = np.concatenate([[last_torque], torque[:-1]])  # the torque leading into each sample
            frozen = (counts == prev_counts) & (np.abs(prev_torque) >= push_Nm)
            if last is None:
                frozen[0] = False  # the run's first sample has nothing to compare with
            resets = np.where(frozen, -1, periods)
            begun = np.maximum.accumulate(np.concatenate([[start], resets]))[1:]
            duration = periods - begun
            trip = np.nonzero(frozen & (duration >= timeout_periods - 1e-9))[0]
            if trip.size:
                k = int(trip[0])
                raise InterlockTripped(
                    f"interlock watchdog: {name} counter frozen at {int(counts[k])} for "
                    f"{duration[k] * self.control_period_s:.3f} s while {float(prev_torque[k]):.4f} N·m is commanded "
                    f"(target period {int(periods[k])})"
                )
            self._state[name] = (int(counts[-1]), float(torque[-1]), int(begun[-1]))
