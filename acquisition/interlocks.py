"""Safety interlocks checked by the run loop every control period.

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

The safe state that follows a trip is the rig's (:meth:`acquisition.rig.Rig.enter_safe_state`):
drive torque off and the reconfiguration motor unpowered.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from acquisition.errors import InterlockTripped, InvalidParameterError
from acquisition.rig import RigCommand, RigSample
from ident.kinematics import (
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
    def from_rig_params(cls, params: Any, **overrides: Any) -> "InterlockLimits":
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
    def from_dict(cls, d: Mapping[str, Any]) -> "InterlockLimits":
        """Inverse of :meth:`to_dict`; unknown keys are a ``TypeError``."""
        return cls(**dict(d))


def _finite(value: Any) -> bool:
    try:
        return math.isfinite(value)
    except TypeError:
        return False


def _all_finite(values: Any) -> bool:
    """True if every value is a finite number (a sum of finite floats stays finite unless it
    overflows, which only makes this conservative; any NaN or inf makes it non-finite)."""
    try:
        return math.isfinite(math.fsum(values))
    except (TypeError, ValueError, OverflowError):
        return False


class Interlocks:
    """Stateful per-cycle checker (one per run).

    Parameters
    ----------
    limits : InterlockLimits
    encoders : mapping
        ``EncoderSpec`` by name (``'flywheel'``, ``'load'``, ``'motor'``).
    control_period_s : float
        Control period, s.

    Notes
    -----
    Call :meth:`check_sample` on every sample before the plan sees it and
    :meth:`check_step` on the plan's output before it reaches the rig. The estimates
    (:attr:`flywheel_speed_rad_per_s`, :attr:`sphere_angle_rad`, :attr:`ratio`) are available
    for display after each :meth:`check_sample`.
    """

    def __init__(self, limits: InterlockLimits, encoders: Mapping[str, Any], control_period_s: float) -> None:
        self.limits = limits
        self.encoders = encoders
        self.control_period_s = float(control_period_s)
        if not (math.isfinite(self.control_period_s) and self.control_period_s > 0):
            raise InvalidParameterError(f"Interlocks: control_period_s must be finite and > 0, got {control_period_s!r}")
        for name in ("flywheel", "load", "motor"):
            if name not in encoders:
                raise InvalidParameterError(f"Interlocks: encoder {name!r} missing; expected flywheel, load and motor")
        self._ratio_map = limits.ratio_map
        self._m2s = limits.motor_to_sphere
        self.reset()

    def reset(self) -> None:
        """Forget all history (start of a run)."""
        self._last_t_s: float | None = None
        self._raw: dict[str, int] = {}
        self._unwrapped: dict[str, int] = {}
        self._fly_hist: deque[tuple[float, int]] = deque(maxlen=self.limits.speed_window_periods + 1)
        self._motor_torque_cmd_Nm = 0.0
        self._drive_torque_cmd_Nm = 0.0
        self._frozen: dict[str, tuple[int | None, float | None]] = {}
        self.flywheel_speed_rad_per_s = 0.0
        self.motor_angle_rad = 0.0
        self.sphere_angle_rad = self._m2s.sphere_angle_at_motor_zero_rad
        self.ratio = float(self._ratio_map.ratio(self.sphere_angle_rad))

    # -- helpers -----------------------------------------------------------------------------

    def _unwrap(self, name: str, raw: int) -> int:
        bits = int(self.encoders[name].counter_bits)
        modulus = 1 << bits
        if name not in self._raw:
            value = raw - modulus if raw >= modulus // 2 else raw  # two's complement start
        else:
            delta = (raw - self._raw[name]) % modulus
            if delta >= modulus // 2:
                delta -= modulus
            value = self._unwrapped[name] + delta
        self._raw[name] = raw
        self._unwrapped[name] = value
        return value

    # -- checks ------------------------------------------------------------------------------

    def check_sample(self, sample: RigSample | None) -> None:
        """Check one sensor sample; raise :class:`InterlockTripped` if any interlock trips."""
        lim = self.limits
        if sample is None:
            raise InterlockTripped("interlock watchdog: sample missing (rig.read() returned None)")
        t_s = getattr(sample, "t_s", None)
        if t_s is None:
            raise InterlockTripped("interlock watchdog: sample missing its time t_s")
        if not _finite(t_s):
            raise InterlockTripped(f"interlock non_finite: sample time t_s is {t_s!r}")
        counts: dict[str, int] = {}
        for name in ("flywheel", "load", "motor"):
            raw = getattr(sample, f"{name}_counts", None)
            if raw is None:
                raise InterlockTripped(f"interlock watchdog: sample at t_s={t_s:.6f} missing {name}_counts")
            if isinstance(raw, float):
                if not math.isfinite(raw):
                    raise InterlockTripped(f"interlock non_finite: {name}_counts is {raw!r} at t_s={t_s:.6f}")
                if raw != int(raw):
                    raise InterlockTripped(f"interlock watchdog: {name}_counts is {raw!r}, not an integer count")
            raw_int = int(raw)
            modulus = 1 << int(self.encoders[name].counter_bits)
            if not 0 <= raw_int < modulus:
                raise InterlockTripped(
                    f"interlock watchdog: {name}_counts is {raw_int}, outside the counter range [0, {modulus})"
                )
            counts[name] = raw_int
        truth = getattr(sample, "truth", None) or {}
        if not _all_finite(truth.values()):  # one sum per cycle; find the culprit only on a trip
            for key, value in truth.items():
                if not _finite(value):
                    raise InterlockTripped(f"interlock non_finite: truth value {key!r} is {value!r} at t_s={t_s:.6f}")
        if self._last_t_s is not None:
            dt = t_s - self._last_t_s
            if dt <= 0:
                raise InterlockTripped(
                    f"interlock watchdog: time not advancing (t_s {self._last_t_s:.6f} then {t_s:.6f})"
                )
            if dt > lim.max_time_gap_periods * self.control_period_s:
                raise InterlockTripped(
                    f"interlock watchdog: sample missing: t_s jumped {dt:.6f} s from {self._last_t_s:.6f} "
                    f"(more than {lim.max_time_gap_periods} control periods of {self.control_period_s} s)"
                )
        self._last_t_s = float(t_s)

        motor = self._unwrap("motor", counts["motor"])
        fly = self._unwrap("flywheel", counts["flywheel"])
        self._unwrap("load", counts["load"])

        # end stops from the motor encoder through the nominal kinematics
        # plain-float forms of MotorToSphere.sphere_angle_rad and RatioMap.ratio (eq. 5.1), per cycle
        self.motor_angle_rad = 2.0 * math.pi * motor / self.encoders["motor"].counts_per_rev
        phi = lim.sphere_angle_at_motor_zero_rad + self.motor_angle_rad / lim.motor_to_sphere_reduction
        self.sphere_angle_rad = phi
        rfr2 = lim.fixed_ratio**2
        phi_c = min(max(phi, 1e-6), math.pi / 2 - 1e-6)
        self.ratio = (-rfr2 * (1.0 + lim.planetary_constant) + lim.planetary_constant * math.tan(phi_c)) / rfr2
        if phi < lim.sphere_angle_min_rad or phi > lim.sphere_angle_max_rad:
            side, stop = ("lower", lim.sphere_angle_min_rad) if phi < lim.sphere_angle_min_rad else ("upper", lim.sphere_angle_max_rad)
            raise InterlockTripped(
                f"interlock end_stop: estimated sphere angle {math.degrees(phi):.2f}° beyond the {side} end stop "
                f"{math.degrees(stop):.2f}° (motor angle {self.motor_angle_rad:.3f} rad, ratio {self.ratio:.3f}, "
                f"t_s={t_s:.6f})"
            )

        # flywheel overspeed from a windowed finite difference of the counter
        self._fly_hist.append((float(t_s), fly))
        if len(self._fly_hist) >= 2:
            t0, c0 = self._fly_hist[0]
            t1, c1 = self._fly_hist[-1]
            cpr = self.encoders["flywheel"].counts_per_rev
            self.flywheel_speed_rad_per_s = 2.0 * math.pi * (c1 - c0) / cpr / (t1 - t0)
        if abs(self.flywheel_speed_rad_per_s) > lim.max_flywheel_speed_rad_per_s:
            raise InterlockTripped(
                f"interlock overspeed: flywheel speed {self.flywheel_speed_rad_per_s:.2f} rad/s above the limit "
                f"{lim.max_flywheel_speed_rad_per_s:.2f} rad/s (t_s={t_s:.6f})"
            )

        # a counter frozen while its actuator is commanded to move: the motor counter against
        # the motor torque limit, the flywheel counter against the drive torque limit (if set)
        self._check_frozen("motor", motor, self._motor_torque_cmd_Nm, lim.motor_torque_limit_Nm, counts, t_s)
        if lim.drive_torque_limit_Nm is not None:
            self._check_frozen("flywheel", fly, self._drive_torque_cmd_Nm, lim.drive_torque_limit_Nm, counts, t_s)

    def _check_frozen(
        self, name: str, unwrapped: int, torque_Nm: float, limit_Nm: float, counts: Mapping[str, int], t_s: float
    ) -> None:
        lim = self.limits
        pushing = abs(torque_Nm) >= lim.frozen_torque_fraction * limit_Nm
        last, since = self._frozen.get(name, (None, None))
        if pushing and last == unwrapped:
            if since is None:
                self._frozen[name] = (unwrapped, float(t_s))
            elif t_s - since >= lim.frozen_counter_timeout_s:
                raise InterlockTripped(
                    f"interlock watchdog: {name} counter frozen at {counts[name]} for {t_s - since:.3f} s while "
                    f"{torque_Nm:.4f} N·m is commanded (t_s={t_s:.6f})"
                )
        else:
            self._frozen[name] = (unwrapped, float(t_s) if pushing else None)

    def check_step(self, command: RigCommand, logged: Sequence[float] = (), names: Sequence[str] = ()) -> None:
        """Check a command (and the plan's logged values) before it reaches the rig."""
        lim = self.limits
        for field_name in ("motor_torque_Nm", "drive_torque_Nm"):
            value = getattr(command, field_name, None)
            if not _finite(value):
                raise InterlockTripped(f"interlock non_finite: commanded {field_name} is {value!r}")
        if abs(command.motor_torque_Nm) > lim.motor_torque_limit_Nm * (1.0 + 1e-9):
            raise InterlockTripped(
                f"interlock torque_limit: commanded motor torque {command.motor_torque_Nm:.4f} N·m exceeds the "
                f"limit {lim.motor_torque_limit_Nm:.4f} N·m"
            )
        if lim.drive_torque_limit_Nm is not None and abs(command.drive_torque_Nm) > lim.drive_torque_limit_Nm * (1.0 + 1e-9):
            raise InterlockTripped(
                f"interlock torque_limit: commanded drive torque {command.drive_torque_Nm:.4f} N·m exceeds the "
                f"limit {lim.drive_torque_limit_Nm:.4f} N·m"
            )
        if not _all_finite(logged):
            for i, value in enumerate(logged):
                if not _finite(value):
                    label = names[i] if i < len(names) else f"#{i}"
                    raise InterlockTripped(f"interlock non_finite: logged command channel {label!r} is {value!r}")
        self._motor_torque_cmd_Nm = float(command.motor_torque_Nm)
        self._drive_torque_cmd_Nm = float(command.drive_torque_Nm)


__all__ = ["INTERLOCK_NAMES", "InterlockLimits", "Interlocks"]
