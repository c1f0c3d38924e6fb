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

from dhcvt.acquisition.errors import InterlockTripped, InvalidParameterError
from dhcvt.acquisition.rig import RigCommand, RigSample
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


def _finite(value: Any) -> bool:
    try:
        return math.isfinite(value)
    except TypeError:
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
        lim = self.limits
        self._last_t_s: float | None = None
        # raw and unwrapped counts of (flywheel, load, motor), set by the first sample
        self._counters: tuple[int, int, int, int, int, int] = (0, 0, 0, 0, 0, 0)
        self._fly_hist: deque[tuple[float, int]] = deque(maxlen=lim.speed_window_periods + 1)
        self._motor_torque_cmd_Nm = 0.0
        self._drive_torque_cmd_Nm = 0.0
        self._frozen: dict[str, tuple[int | None, float | None]] = {}
        self._frozen_motor: tuple[int | None, float | None] = (None, None)  # (unwrapped count, since t_s)
        self.flywheel_speed_rad_per_s = 0.0
        self.motor_angle_rad = 0.0
        self.sphere_angle_rad = self._m2s.sphere_angle_at_motor_zero_rad
        # Per-cycle constants, computed once so that each check is a plain float comparison
        # (the expressions are the same as in the checks, so the results are bit-identical).
        enc = self.encoders
        self._modulus = tuple(1 << int(enc[name].counter_bits) for name in ("flywheel", "load", "motor"))
        self._max_gap_s = lim.max_time_gap_periods * self.control_period_s
        self._two_pi = 2.0 * math.pi
        self._motor_cpr = enc["motor"].counts_per_rev
        self._flywheel_cpr = enc["flywheel"].counts_per_rev
        self._motor_push_Nm = lim.frozen_torque_fraction * lim.motor_torque_limit_Nm
        self._drive_push_Nm = (
            None if lim.drive_torque_limit_Nm is None else lim.frozen_torque_fraction * lim.drive_torque_limit_Nm
        )
        self._motor_cmd_max_Nm = lim.motor_torque_limit_Nm * (1.0 + 1e-9)
        self._drive_cmd_max_Nm = (
            math.inf if lim.drive_torque_limit_Nm is None else lim.drive_torque_limit_Nm * (1.0 + 1e-9)
        )

    @property
    def ratio(self) -> float:
        """Ratio r(φ) of the latest estimated sphere angle (eq. 5.1, φ clipped into (0, π/2)).

        Computed on demand (it is for display and trip messages only).
        """
        lim = self.limits
        rfr2 = lim.fixed_ratio**2
        phi_c = min(max(self.sphere_angle_rad, 1e-6), math.pi / 2 - 1e-6)
        return (-rfr2 * (1.0 + lim.planetary_constant) + lim.planetary_constant * math.tan(phi_c)) / rfr2

    # -- helpers -----------------------------------------------------------------------------

    def _validated(self, sample: RigSample | None) -> tuple[float, int, int, int]:
        """Full validation of a sample that the fast path did not accept.

        Raises the watchdog / non_finite trip for a missing or malformed sample; otherwise
        returns ``(t_s, flywheel, load, motor)`` with the counts as ints.
        """
        if sample is None:
            raise InterlockTripped("interlock watchdog: sample missing (rig.read() returned None)")
        t_s = getattr(sample, "t_s", None)
        if t_s is None:
            raise InterlockTripped("interlock watchdog: sample missing its time t_s")
        if not _finite(t_s):
            raise InterlockTripped(f"interlock non_finite: sample time t_s is {t_s!r}")
        counts = []
        for name, modulus in zip(("flywheel", "load", "motor"), self._modulus, strict=True):
            raw = getattr(sample, f"{name}_counts", None)
            if raw is None:
                raise InterlockTripped(f"interlock watchdog: sample at t_s={t_s:.6f} missing {name}_counts")
            if isinstance(raw, float):
                if not math.isfinite(raw):
                    raise InterlockTripped(f"interlock non_finite: {name}_counts is {raw!r} at t_s={t_s:.6f}")
                if raw != int(raw):
                    raise InterlockTripped(f"interlock watchdog: {name}_counts is {raw!r}, not an integer count")
            raw_int = int(raw)
            if not 0 <= raw_int < modulus:
                raise InterlockTripped(
                    f"interlock watchdog: {name}_counts is {raw_int}, outside the counter range [0, {modulus})"
                )
            counts.append(raw_int)
        return t_s, counts[0], counts[1], counts[2]

    # -- checks ------------------------------------------------------------------------------

    def check_sample(self, sample: RigSample | None) -> None:
        """Check one sensor sample; raise :class:`InterlockTripped` if any interlock trips.

        Every interlock is evaluated on every call. A well-formed sample (float finite time,
        int counts within the counter range) takes a fast path of plain comparisons; anything
        else goes through the full validation, which names what is wrong.
        """
        try:
            t_s = sample.t_s  # type: ignore[union-attr]
            fly_raw = sample.flywheel_counts  # type: ignore[union-attr]
            load_raw = sample.load_counts  # type: ignore[union-attr]
            motor_raw = sample.motor_counts  # type: ignore[union-attr]
        except AttributeError:
            fly_raw = None
        mod_f, mod_l, mod_m = self._modulus
        if not (
            type(fly_raw) is int and type(load_raw) is int and type(motor_raw) is int and type(t_s) is float
            and t_s - t_s == 0.0  # finite (inf - inf and NaN are NaN)
            and 0 <= fly_raw < mod_f and 0 <= load_raw < mod_l and 0 <= motor_raw < mod_m
        ):
            t_s, fly_raw, load_raw, motor_raw = self._validated(sample)
        truth = getattr(sample, "truth", None)
        if truth:
            # one sum per cycle (a sum of finite floats overflows only above 1e308, which
            # merely sends it to the per-value check); find the culprit only on a trip
            try:
                finite = math.isfinite(sum(truth.values(), 0.0))
            except (TypeError, ValueError, OverflowError, AttributeError):
                finite = False
            if not finite:
                for key, value in truth.items():
                    if not _finite(value):
                        raise InterlockTripped(
                            f"interlock non_finite: truth value {key!r} is {value!r} at t_s={t_s:.6f}"
                        )
        last_t_s = self._last_t_s
        if last_t_s is not None:
            dt = t_s - last_t_s
            if dt <= 0:
                raise InterlockTripped(
                    f"interlock watchdog: time not advancing (t_s {last_t_s:.6f} then {t_s:.6f})"
                )
            if dt > self._max_gap_s:
                lim = self.limits
                raise InterlockTripped(
                    f"interlock watchdog: sample missing: t_s jumped {dt:.6f} s from {last_t_s:.6f} "
                    f"(more than {lim.max_time_gap_periods} control periods of {self.control_period_s} s)"
                )
            # unwrap the counters (shortest signed step modulo the counter range); the state
            # (raw, unwrapped) of the three counters lives in one tuple
            prev_f, prev_l, prev_m, fly, load, motor = self._counters
            delta = (motor_raw - prev_m) % mod_m
            motor += delta - mod_m if delta >= mod_m >> 1 else delta
            delta = (fly_raw - prev_f) % mod_f
            fly += delta - mod_f if delta >= mod_f >> 1 else delta
            delta = (load_raw - prev_l) % mod_l
            load += delta - mod_l if delta >= mod_l >> 1 else delta
        else:  # first sample: two's complement start
            motor = motor_raw - mod_m if motor_raw >= mod_m >> 1 else motor_raw
            fly = fly_raw - mod_f if fly_raw >= mod_f >> 1 else fly_raw
            load = load_raw - mod_l if load_raw >= mod_l >> 1 else load_raw
        self._counters = (fly_raw, load_raw, motor_raw, fly, load, motor)
        self._last_t_s = t_s = float(t_s)

        # end stops from the motor encoder through the nominal kinematics (plain-float form of
        # MotorToSphere.sphere_angle_rad, appendix A.2)
        lim = self.limits
        self.motor_angle_rad = motor_angle_rad = self._two_pi * motor / self._motor_cpr
        phi = lim.sphere_angle_at_motor_zero_rad + motor_angle_rad / lim.motor_to_sphere_reduction
        self.sphere_angle_rad = phi
        if phi < lim.sphere_angle_min_rad or phi > lim.sphere_angle_max_rad:
            side, stop = ("lower", lim.sphere_angle_min_rad) if phi < lim.sphere_angle_min_rad else ("upper", lim.sphere_angle_max_rad)
            raise InterlockTripped(
                f"interlock end_stop: estimated sphere angle {math.degrees(phi):.2f}° beyond the {side} end stop "
                f"{math.degrees(stop):.2f}° (motor angle {motor_angle_rad:.3f} rad, ratio {self.ratio:.3f}, "
                f"t_s={t_s:.6f})"
            )

        # flywheel overspeed from a windowed finite difference of the counter
        hist = self._fly_hist
        hist.append((t_s, fly))
        if len(hist) >= 2:
            t0, c0 = hist[0]
            self.flywheel_speed_rad_per_s = self._two_pi * (fly - c0) / self._flywheel_cpr / (t_s - t0)
        if abs(self.flywheel_speed_rad_per_s) > lim.max_flywheel_speed_rad_per_s:
            raise InterlockTripped(
                f"interlock overspeed: flywheel speed {self.flywheel_speed_rad_per_s:.2f} rad/s above the limit "
                f"{lim.max_flywheel_speed_rad_per_s:.2f} rad/s (t_s={t_s:.6f})"
            )

        # a counter frozen while its actuator is commanded to move: the motor counter against
        # the motor torque limit, the flywheel counter against the drive torque limit (if set)
        # (the motor check inline: it runs every cycle; same logic as _check_frozen)
        if abs(self._motor_torque_cmd_Nm) >= self._motor_push_Nm:
            last, since = self._frozen_motor
            if last != motor:
                self._frozen_motor = (motor, t_s)
            elif since is None:
                self._frozen_motor = (motor, t_s)
            elif t_s - since >= lim.frozen_counter_timeout_s:
                raise InterlockTripped(
                    f"interlock watchdog: motor counter frozen at {motor_raw} for {t_s - since:.3f} s while "
                    f"{self._motor_torque_cmd_Nm:.4f} N·m is commanded (t_s={t_s:.6f})"
                )
        else:
            self._frozen_motor = (motor, None)
        if self._drive_push_Nm is not None:
            self._check_frozen("flywheel", fly, self._drive_torque_cmd_Nm, self._drive_push_Nm, fly_raw, t_s)

    def _check_frozen(
        self, name: str, unwrapped: int, torque_Nm: float, push_Nm: float, raw: int, t_s: float
    ) -> None:
        """Watchdog on a counter frozen while ``|torque_Nm| >= push_Nm`` (fraction · limit)."""
        pushing = abs(torque_Nm) >= push_Nm
        last, since = self._frozen.get(name, (None, None))
        if pushing and last == unwrapped:
            if since is None:
                self._frozen[name] = (unwrapped, t_s)
            elif t_s - since >= self.limits.frozen_counter_timeout_s:
                raise InterlockTripped(
                    f"interlock watchdog: {name} counter frozen at {raw} for {t_s - since:.3f} s while "
                    f"{torque_Nm:.4f} N·m is commanded (t_s={t_s:.6f})"
                )
        else:
            self._frozen[name] = (unwrapped, t_s if pushing else None)

    def check_step(self, command: RigCommand, logged: Sequence[float] = (), names: Sequence[str] = ()) -> None:
        """Check a command (and the plan's logged values) before it reaches the rig."""
        try:
            motor_Nm: float | None = command.motor_torque_Nm
            drive_Nm: float | None = command.drive_torque_Nm
        except AttributeError:
            motor_Nm = drive_Nm = None
        if not (
            type(motor_Nm) is float and type(drive_Nm) is float
            and motor_Nm - motor_Nm == 0.0 and drive_Nm - drive_Nm == 0.0  # finite
            and abs(motor_Nm) <= self._motor_cmd_max_Nm and abs(drive_Nm) <= self._drive_cmd_max_Nm
        ):
            self._check_command_slow(command)
        try:
            finite = math.isfinite(sum(logged, 0.0))
        except (TypeError, ValueError, OverflowError):
            finite = False
        if not finite:
            for i, value in enumerate(logged):
                if not _finite(value):
                    label = names[i] if i < len(names) else f"#{i}"
                    raise InterlockTripped(f"interlock non_finite: logged command channel {label!r} is {value!r}")
        self._motor_torque_cmd_Nm = float(command.motor_torque_Nm)
        self._drive_torque_cmd_Nm = float(command.drive_torque_Nm)

    def _check_command_slow(self, command: RigCommand) -> None:
        """Full command check for commands the fast path did not accept (names what trips)."""
        lim = self.limits
        for field_name in ("motor_torque_Nm", "drive_torque_Nm"):
            value = getattr(command, field_name, None)
            if not _finite(value):
                raise InterlockTripped(f"interlock non_finite: commanded {field_name} is {value!r}")
        if abs(command.motor_torque_Nm) > self._motor_cmd_max_Nm:
            raise InterlockTripped(
                f"interlock torque_limit: commanded motor torque {command.motor_torque_Nm:.4f} N·m exceeds the "
                f"limit {lim.motor_torque_limit_Nm:.4f} N·m"
            )
        if lim.drive_torque_limit_Nm is not None and abs(command.drive_torque_Nm) > self._drive_cmd_max_Nm:
            raise InterlockTripped(
                f"interlock torque_limit: commanded drive torque {command.drive_torque_Nm:.4f} N·m exceeds the "
                f"limit {lim.drive_torque_limit_Nm:.4f} N·m"
            )


__all__ = ["INTERLOCK_NAMES", "InterlockLimits", "Interlocks"]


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
    for name in samples.dtype.names:
        column = samples[name]
        if column.dtype.kind == "f" and not name.startswith("truth_") and not np.all(np.isfinite(column)):
            k = int(np.nonzero(~np.isfinite(column))[0][0])
            raise InterlockTripped(f"interlock non_finite: {name} = {float(column[k])!r} at period {int(periods[k])}")
    for name, column in zip(logged_names, logged, strict=True):
        column = np.asarray(column, dtype=float)
        if not np.all(np.isfinite(column)):
            k = int(np.nonzero(~np.isfinite(column))[0][0])
            raise InterlockTripped(f"interlock non_finite: {name} = {float(column[k])!r} at period {int(periods[k])}")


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
