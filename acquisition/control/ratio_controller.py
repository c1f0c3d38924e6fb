"""Ratio controller of the reconfiguration mechanism (report §2.2.4 after Bonilla 2016).

Signal path, once per control period::

    r_des ──clamp──▶ φ_des = RatioMap.sphere_angle_rad(r_des)          (inverse of eq. 5.1)
          ──[ratio feedback, optional]──▶ φ_cmd = φ_des + Δφ(r_m)      (acquisition.control.ratio_feedback)
          ──hook───▶ θ_cmd = compensator.step(φ_cmd)    if a compensator is plugged in
                     θ_cmd = MotorToSphere.motor_angle_rad(φ_cmd)   otherwise (nominal, rigid)
          ──────────▶ τ_m = τ_ff + PID(θ_cmd − θ_motor),  clamped to ±motor_torque_limit_Nm

* **Feed-forward** τ_ff (Bonilla 2016): the gravity-compensator residual
  ``reconfiguration.gravity_residual_torque_at_motor_Nm(φ_des)`` (the static motor torque that
  gravity minus the compensator spring needs) plus, optionally, the mechanism's friction
  ``coulomb·tanh(θ̇_cmd/v_s) + viscous·θ̇_cmd`` at the filtered command velocity θ̇_cmd.
* **Feedback**: PID on the motor encoder angle, series form
  ``C(s) = K_p·(1 + 1/(s·τ_i))·(1 + s·τ_z)/(1 + s·τ_p)``, tuned as a rigid mass at the motor with
  the rules of thumb of report eq. 2.6–2.8 at ω_c ≈ 100 rad/s (the report's ratio-loop bandwidth,
  §2.2.4) on ``reconfiguration.reflected_inertia_at_motor_kg_m2()``; τ_i = 2·τ_z costs
  atan(1/(2√β)) ≈ 9° of phase at ω_c for β = 10. Lead-lag by Tustin, integral by forward Euler
  with conditional integration (the integral stops while the torque is saturated in the
  direction it pushes: no wind-up).
* **Ratio feedback** (optional, report §6.2 rec. 1; off unless ``feedback`` is given): a slow PI
  on the *measured* ratio r_m = ω_l/ω_f (encoder velocity estimates) corrects the desired sphere
  angle before the hook, Δφ = clamp(K_p·e + K_i·∫e dt), e = φ_des − Φ(r_m), with clamping
  anti-windup and a hold below a minimum flywheel speed; equations and tuning in
  :mod:`acquisition.control.ratio_feedback`. Without it φ_cmd = φ_des.

The hysteresis-compensator hook
-------------------------------
The only place where the sphere angle the rig *should* reach becomes a motor angle is the hook.
Pass any object with::

    step(desired_sphere_angle_rad: float) -> motor_angle_cmd_rad: float
    reset() -> None

(the hysteresis package's streaming compensator, H⁻¹ of the fitted motor-angle ↦ sphere-angle
model, has exactly this shape: ``hysteresis.load_compensator(path).compensator()``). It is called
once per period, in time order, and reset by :meth:`RatioController.reset`; it holds its own
state (the play operators' memory). The plans reset it, at their first sample, to a virgin state
at the measured motor angle when its ``reset`` takes an argument (``reset(input_value)``). Without a
compensator the nominal relation φ = φ₀ + θ/201.57 is inverted, which is what the report's
controller did and why the rig ran at r ≈ 0.3 when 0 was commanded.

Examples
--------
>>> from dhcvt.ident.kinematics import MotorToSphere, RatioMap
>>> p = RatioControllerParams.design(reflected_inertia_at_motor_kg_m2=2e-5, motor_torque_limit_Nm=0.5)
>>> c = RatioController(p, RatioMap(), MotorToSphere(), dt_s=0.001)
>>> out = c.step(ratio_desired=0.0, motor_angle_rad=0.0)
>>> abs(out.motor_angle_cmd_rad) < 1e-9   # r = 0 is the homing position
True
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, Protocol, runtime_checkable

from dhcvt.acquisition.control.ratio_feedback import RatioFeedback, RatioFeedbackParams
from dhcvt.acquisition.control.servo import ServoPDParams, rule_of_thumb_pd, tustin_lead_lag
from dhcvt.hysteresis.errors import InvalidParameterError
from dhcvt.ident.kinematics import MotorToSphere, RatioMap


def _accepts_argument(method: Callable[..., Any]) -> bool:
    """Whether ``method`` takes at least one positional argument."""
    try:
        params = inspect.signature(method).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD, p.VAR_POSITIONAL) for p in params)


@runtime_checkable
class HysteresisCompensator(Protocol):
    """What the ratio controller's hook accepts (see the module docstring)."""

    def step(self, desired_sphere_angle_rad: float) -> float:
        """Motor angle command in rad for the desired sphere angle in rad."""
        ...

    def reset(self) -> None:
        """Return to the initial (virgin or homed) state."""
        ...


@runtime_checkable
class InputFrictionFeedForward(Protocol):
    """An input-friction feed-forward (report §6.2 rec. 3): torque at the flywheel shaft."""

    def torque_Nm(self, flywheel_velocity_rad_per_s: float) -> float:
        """Drive torque in N·m that offsets the identified input friction at this velocity."""
        ...


@dataclass(frozen=True)
class CoulombViscousFeedForward:
    """Smooth Coulomb + viscous friction feed-forward, τ = f·(F_c·tanh(ω/v_s) + b·ω).

    Parameters
    ----------
    coulomb_torque_Nm : float
        F_c, N·m (≥ 0).
    viscous_Nm_s_per_rad : float
        b, N·m·s/rad (≥ 0).
    smoothing_velocity_rad_per_s : float
        v_s of the tanh, rad/s (> 0).
    fraction : float
        f, share of the identified friction to offset (0…1; < 1 keeps the model error from
        accelerating the flywheel on its own).

    Examples
    --------
    >>> ff = CoulombViscousFeedForward(0.1, 0.001, 0.5)
    >>> round(ff.torque_Nm(10.0), 4), round(ff.torque_Nm(-10.0), 4)
    (0.11, -0.11)
    """

    coulomb_torque_Nm: float
    viscous_Nm_s_per_rad: float = 0.0
    smoothing_velocity_rad_per_s: float = 0.5
    fraction: float = 1.0

    def __post_init__(self) -> None:
        for name in ("coulomb_torque_Nm", "viscous_Nm_s_per_rad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InvalidParameterError(f"CoulombViscousFeedForward.{name} must be finite and >= 0, got {v!r}")
        if not (math.isfinite(self.smoothing_velocity_rad_per_s) and self.smoothing_velocity_rad_per_s > 0):
            raise InvalidParameterError(
                "CoulombViscousFeedForward.smoothing_velocity_rad_per_s must be finite and > 0, "
                f"got {self.smoothing_velocity_rad_per_s!r}"
            )
        if not (0.0 <= self.fraction <= 1.0):
            raise InvalidParameterError(f"CoulombViscousFeedForward.fraction must be in [0, 1], got {self.fraction!r}")

    def torque_Nm(self, flywheel_velocity_rad_per_s: float) -> float:
        w = float(flywheel_velocity_rad_per_s)
        return self.fraction * (
            self.coulomb_torque_Nm * math.tanh(w / self.smoothing_velocity_rad_per_s) + self.viscous_Nm_s_per_rad * w
        )

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CoulombViscousFeedForward:
        return cls(**d)


@dataclass(frozen=True)
class RatioControllerParams:
    """Tuning of the ratio controller (gains at the motor shaft).

    Parameters
    ----------
    proportional_gain_Nm_per_rad : float
        K_p, N·m per rad of motor angle error.
    zero_time_constant_s, pole_time_constant_s : float
        τ_z > τ_p of the lead-lag, s.
    integral_time_constant_s : float
        τ_i, s (``math.inf`` disables the integral).
    motor_torque_limit_Nm : float
        Clamp on the motor torque, N·m.
    bandwidth_rad_per_s : float
        Design crossover (informative), rad/s.
    coulomb_torque_Nm, viscous_Nm_s_per_rad, friction_smoothing_velocity_rad_per_s : float
        Optional friction feed-forward of the mechanism at the motor shaft (default 0: off),
        from a reconfiguration friction fit (``friction-sweep`` plan).
    command_velocity_filter_s : float
        Time constant of the first-order filter on the command's finite difference that gives
        θ̇_cmd for the friction feed-forward, s.
    gravity_feedforward : bool
        Add the gravity-compensator residual (True by default).
    ratio_min, ratio_max : float
        The desired ratio is clamped to this range.
    """

    proportional_gain_Nm_per_rad: float
    zero_time_constant_s: float
    pole_time_constant_s: float
    integral_time_constant_s: float
    motor_torque_limit_Nm: float
    bandwidth_rad_per_s: float = 100.0
    coulomb_torque_Nm: float = 0.0
    viscous_Nm_s_per_rad: float = 0.0
    friction_smoothing_velocity_rad_per_s: float = 1.0
    command_velocity_filter_s: float = 0.01
    gravity_feedforward: bool = True
    ratio_min: float = -3.5
    ratio_max: float = 3.5

    def __post_init__(self) -> None:
        ServoPDParams(self.proportional_gain_Nm_per_rad, self.zero_time_constant_s, self.pole_time_constant_s)
        for name in ("integral_time_constant_s", "motor_torque_limit_Nm", "friction_smoothing_velocity_rad_per_s", "command_velocity_filter_s"):
            v = getattr(self, name)
            if not (v > 0 and not math.isnan(v)):
                raise InvalidParameterError(f"RatioControllerParams.{name} must be > 0, got {v!r}")
        for name in ("coulomb_torque_Nm", "viscous_Nm_s_per_rad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InvalidParameterError(f"RatioControllerParams.{name} must be finite and >= 0, got {v!r}")
        if not self.ratio_min < self.ratio_max:
            raise InvalidParameterError(
                f"RatioControllerParams: need ratio_min < ratio_max, got {self.ratio_min!r}, {self.ratio_max!r}"
            )

    @classmethod
    def design(
        cls,
        reflected_inertia_at_motor_kg_m2: float,
        motor_torque_limit_Nm: float,
        *,
        bandwidth_rad_per_s: float = 100.0,
        beta: float = 10.0,
        integral_factor: float = 2.0,
        **options: Any,
    ) -> RatioControllerParams:
        """Rigid-mass PID at the motor: eq. 2.6–2.8 at ω_c = bandwidth, τ_i = integral_factor·τ_z."""
        pd = rule_of_thumb_pd(bandwidth_rad_per_s, reflected_inertia_at_motor_kg_m2, beta)
        if not (integral_factor > 0):
            raise InvalidParameterError(f"integral_factor must be > 0, got {integral_factor!r}")
        return cls(
            proportional_gain_Nm_per_rad=pd.proportional_gain_Nm_per_rad,
            zero_time_constant_s=pd.zero_time_constant_s,
            pole_time_constant_s=pd.pole_time_constant_s,
            integral_time_constant_s=integral_factor * pd.zero_time_constant_s,
            motor_torque_limit_Nm=float(motor_torque_limit_Nm),
            bandwidth_rad_per_s=float(bandwidth_rad_per_s),
            **options,
        )

    @classmethod
    def from_rig(cls, rig_params: Any, **options: Any) -> RatioControllerParams:
        """Design from an ``acquisition.rig_params.RigParams`` (reflected inertia, torque limit, range)."""
        rec = rig_params.reconfiguration
        options.setdefault("ratio_min", float(rig_params.ratio_min))
        options.setdefault("ratio_max", float(rig_params.ratio_max))
        return cls.design(
            float(rec.reflected_inertia_at_motor_kg_m2()), float(rec.motor_torque_limit_Nm), **options
        )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RatioControllerParams:
        return cls(**d)


@dataclass(frozen=True)
class RatioControlOutput:
    """What the ratio controller computed for one period."""

    motor_torque_Nm: float
    motor_angle_cmd_rad: float
    sphere_angle_desired_rad: float
    ratio_desired: float
    feedforward_torque_Nm: float
    saturated: bool


class RatioController:
    """Stateful ratio controller: ``step(r_des, θ_motor) -> RatioControlOutput``; ``reset()``.

    Parameters
    ----------
    params : RatioControllerParams
    ratio_map : RatioMap
        Eq. 5.1 (``rig_params.ratio_map``).
    motor_to_sphere : MotorToSphere
        The nominal rigid relation (``rig_params.motor_to_sphere``), used when no compensator.
    dt_s : float
        Control period, s.
    gravity_residual_torque_at_motor_Nm : callable | None
        φ ↦ static motor torque (``rig_params.reconfiguration.gravity_residual_torque_at_motor_Nm``);
        None: no gravity feed-forward.
    compensator : HysteresisCompensator | None
        The hook (module docstring). None: nominal relation.
    feedback : RatioFeedbackParams | None
        The ratio feedback on the measured ratio (module docstring). None (default): off.
    """

    def __init__(
        self,
        params: RatioControllerParams,
        ratio_map: RatioMap,
        motor_to_sphere: MotorToSphere,
        dt_s: float,
        *,
        gravity_residual_torque_at_motor_Nm: Callable[[float], float] | None = None,
        compensator: HysteresisCompensator | None = None,
        feedback: RatioFeedbackParams | None = None,
    ) -> None:
        if compensator is not None and not (callable(getattr(compensator, "step", None)) and callable(getattr(compensator, "reset", None))):
            raise InvalidParameterError(
                "RatioController: compensator must have step(desired_sphere_angle_rad) -> motor_angle_cmd_rad "
                f"and reset(); got {type(compensator).__name__}"
            )
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise InvalidParameterError(f"RatioController: dt_s must be finite and > 0, got {dt_s!r}")
        self.ratio_map = ratio_map
        self.motor_to_sphere = motor_to_sphere
        self.dt_s = float(dt_s)
        self.gravity_residual = gravity_residual_torque_at_motor_Nm
        self.compensator = compensator
        self.feedback = None if feedback is None else RatioFeedback(feedback, self.dt_s)
        self.params = params  # also derives the per-period constants (see the setter)
        self.reset()

    @property
    def params(self) -> RatioControllerParams:
        """The tuning; setting it (or :meth:`retune`) re-derives the lead-lag coefficients."""
        return self._params

    @params.setter
    def params(self, params: RatioControllerParams) -> None:
        self._params = params
        pd = ServoPDParams(params.proportional_gain_Nm_per_rad, params.zero_time_constant_s, params.pole_time_constant_s)
        self._b0, self._b1, self._a1 = tustin_lead_lag(pd, self.dt_s)
        dt = self.dt_s
        limit = params.motor_torque_limit_Nm
        # What _track_values needs each period, each by the expression it used to evaluate there.
        self._consts = (
            dt,
            dt / (params.command_velocity_filter_s + dt),  # command-velocity filter gain
            bool(params.gravity_feedforward),
            bool(params.coulomb_torque_Nm or params.viscous_Nm_s_per_rad),
            params.proportional_gain_Nm_per_rad,
            limit,
            -limit,
            math.isfinite(params.integral_time_constant_s),
            params.integral_time_constant_s,
            -2.0 * limit,
            2.0 * limit,
            self._b0,
            self._b1,
            self._a1,
        )

    @classmethod
    def from_rig(
        cls,
        rig_params: Any,
        dt_s: float | None = None,
        *,
        compensator: HysteresisCompensator | None = None,
        feedback: RatioFeedbackParams | None = None,
        **options: Any,
    ) -> RatioController:
        """Controller for a rig: tuning by :meth:`RatioControllerParams.from_rig`, maps from the rig."""
        params = RatioControllerParams.from_rig(rig_params, **options)
        return cls(
            params,
            rig_params.ratio_map,
            rig_params.motor_to_sphere,
            float(rig_params.control_period_s) if dt_s is None else dt_s,
            gravity_residual_torque_at_motor_Nm=rig_params.reconfiguration.gravity_residual_torque_at_motor_Nm,
            compensator=compensator,
            feedback=feedback,
        )

    def retune(self, params: RatioControllerParams) -> None:
        """Switch to new gains between two periods, keeping the state.

        The integral (a torque, N·m) and the compensator's memory carry over, so the torque does
        not jump by more than the change of the proportional/lead-lag part. Used by the ``cpa``
        plan to raise the bandwidth for its motion phase only.
        """
        if not isinstance(params, RatioControllerParams):
            raise InvalidParameterError(
                f"RatioController.retune: params must be RatioControllerParams, got {type(params).__name__}"
            )
        self.params = params

    def reset(self, motor_angle_rad: float | None = None) -> None:
        """Clear the PID memory, the command-velocity filter and the compensator's state.

        With ``motor_angle_rad`` (the motor angle the rig rests at), a compensator whose
        ``reset`` accepts an input value (the hysteresis package's ``Compensator.reset(input_value)``)
        restarts from a virgin state at that angle; otherwise ``reset()`` is called bare.
        """
        self._e_prev = 0.0
        self._v_prev = 0.0
        self._integral = 0.0
        self._cmd_prev: float | None = None
        self._cmd_velocity = 0.0
        self._started = False
        self._setpoint_cache: tuple = (None, None, None, 0.0, None)  # see step_values
        self._comp_clamped = False
        if self.feedback is not None:
            self.feedback.reset()
        if self.compensator is not None:
            # a compensator may take its starting input (the protocol's reset takes none)
            reset: Callable[..., None] = self.compensator.reset
            if motor_angle_rad is not None and _accepts_argument(reset):
                reset(float(motor_angle_rad))
            else:
                self.compensator.reset()

    def motor_angle_command_rad(self, sphere_angle_desired_rad: float) -> float:
        """The hook: desired sphere angle → motor angle command (compensator or nominal)."""
        if self.compensator is not None:
            return float(self.compensator.step(sphere_angle_desired_rad))
        return float(self.motor_to_sphere.motor_angle_rad(sphere_angle_desired_rad))

    def sphere_angle_command_rad(
        self,
        sphere_angle_desired_rad: float,
        flywheel_velocity_rad_per_s: float | None,
        load_velocity_rad_per_s: float | None,
        *,
        feedback_active: bool = True,
    ) -> float:
        """φ_cmd = φ_des + Δφ of the ratio feedback (φ_des itself without feedback).

        Velocities None (not measured) or ``feedback_active`` False: the feedback holds.
        """
        fb = self.feedback
        phi = float(sphere_angle_desired_rad)
        if fb is None:
            return phi
        if flywheel_velocity_rad_per_s is None or load_velocity_rad_per_s is None:
            return phi + fb.step(phi, self.ratio_map.sphere_angle_rad, 0.0, 0.0, active=False)
        return phi + fb.step(phi, self.ratio_map.sphere_angle_rad, flywheel_velocity_rad_per_s,
                             load_velocity_rad_per_s, active=feedback_active)

    def step(
        self,
        ratio_desired: float,
        motor_angle_rad: float,
        flywheel_velocity_rad_per_s: float | None = None,
        load_velocity_rad_per_s: float | None = None,
    ) -> RatioControlOutput:
        """One period: desired ratio and measured motor angle (rad) → motor torque and command.

        The velocity estimates (rad/s) feed the ratio feedback when it is configured.
        """
        return RatioControlOutput(*self.step_values(ratio_desired, motor_angle_rad, flywheel_velocity_rad_per_s,
                                                    load_velocity_rad_per_s))

    def step_values(
        self,
        ratio_desired: float,
        motor_angle_rad: float,
        flywheel_velocity_rad_per_s: float | None = None,
        load_velocity_rad_per_s: float | None = None,
    ) -> tuple[float, float, float, float, float, bool]:
        """:meth:`step` without building the output object (the plans' 1 kHz path).

        With the ratio feedback, ``sphere_angle_desired_rad`` of the output is the corrected
        φ_cmd = φ_des + Δφ (where the sphere is sent).

        Returns
        -------
        tuple
            The fields of :class:`RatioControlOutput` in its order: (motor_torque_Nm,
            motor_angle_cmd_rad, sphere_angle_desired_rad, ratio_desired, feedforward_torque_Nm,
            saturated).
        """
        p = self._params
        r = float(ratio_desired)
        lo, hi = p.ratio_min, p.ratio_max
        r = lo if lo > r else r  # min(max(r, lo), hi), as in _track_values
        r = hi if hi < r else r
        # Held set-points (a plan's constant or level, the clamp bound) come back as the very same
        # float object period after period: then φ_des and the nominal command are the values
        # computed for it before (pure functions of r on the frozen maps), not recomputed. The
        # identity test is exact: the cache keeps the object alive, so equal identity means the
        # same bits. A compensator is still stepped every period (it has memory).
        ratio_map, motor_to_sphere = self.ratio_map, self.motor_to_sphere
        cached_r, cached_map, cached_m2s, phi, nominal = self._setpoint_cache
        if not (r is cached_r and ratio_map is cached_map and motor_to_sphere is cached_m2s):
            phi = float(ratio_map.sphere_angle_rad(r))
            nominal = None
        self._setpoint_cache = (r, ratio_map, motor_to_sphere, phi, nominal)
        compensator = self.compensator
        if self.feedback is not None:
            # anti-windup: hold while the compensator clamped its command (last period)
            phi = self.sphere_angle_command_rad(phi, flywheel_velocity_rad_per_s, load_velocity_rad_per_s,
                                                feedback_active=not self._comp_clamped)
            nominal = None
        if compensator is not None:
            cmd = float(compensator.step(phi))
            self._comp_clamped = bool(getattr(compensator, "clamped", False))
        else:
            if nominal is None:
                nominal = float(motor_to_sphere.motor_angle_rad(phi))
                if self.feedback is None:
                    self._setpoint_cache = (r, ratio_map, motor_to_sphere, phi, nominal)
            cmd = nominal
        return self._track_values(cmd, float(motor_angle_rad), phi, float(r))

    def track(
        self,
        motor_angle_cmd_rad: float,
        motor_angle_rad: float,
        *,
        sphere_angle_desired_rad: float | None = None,
        ratio_desired: float | None = None,
    ) -> RatioControlOutput:
        """Track a motor angle command directly (used by ``step`` and by motor-angle plans).

        ``sphere_angle_desired_rad`` sets where the gravity residual is evaluated (default: the
        nominal sphere angle of the command).
        """
        return RatioControlOutput(*self.track_values(
            motor_angle_cmd_rad, motor_angle_rad,
            sphere_angle_desired_rad=sphere_angle_desired_rad, ratio_desired=ratio_desired,
        ))

    def track_values(
        self,
        motor_angle_cmd_rad: float,
        motor_angle_rad: float,
        *,
        sphere_angle_desired_rad: float | None = None,
        ratio_desired: float | None = None,
    ) -> tuple[float, float, float, float, float, bool]:
        """:meth:`track` without building the output object (fields as :meth:`step_values`)."""
        cmd = float(motor_angle_cmd_rad)
        phi = (
            float(self.motor_to_sphere.sphere_angle_rad(cmd))
            if sphere_angle_desired_rad is None
            else float(sphere_angle_desired_rad)
        )
        if ratio_desired is None:
            ratio_desired = float(self.ratio_map.ratio(phi))
        return self._track_values(cmd, float(motor_angle_rad), phi, float(ratio_desired))

    def _track_values(
        self, cmd: float, motor_angle_rad: float, phi: float, ratio_desired: float
    ) -> tuple[float, float, float, float, float, bool]:
        """The PID with feed-forward; all arguments already floats (rad, rad, rad, 1).

        Clamps are written as ``lo if lo > x else x`` / ``hi if hi < y else y``, which is what
        ``min(max(x, lo), hi)`` returns for every input (NaN and signed zeros included).
        """
        (dt, alpha, gravity_on, friction_on, kp, limit, neg_limit, integrate, tau_i, i_lo, i_hi,
         b0, b1, a1) = self._consts
        # Command velocity for the friction feed-forward: filtered backward difference.
        cmd_prev = self._cmd_prev
        if cmd_prev is not None:
            raw_velocity = (cmd - cmd_prev) / dt
            self._cmd_velocity += alpha * (raw_velocity - self._cmd_velocity)
        self._cmd_prev = cmd
        ff = 0.0
        if gravity_on and self.gravity_residual is not None:
            ff += float(self.gravity_residual(phi))
        if friction_on:
            p = self._params
            v = self._cmd_velocity
            ff += p.coulomb_torque_Nm * math.tanh(v / p.friction_smoothing_velocity_rad_per_s) + p.viscous_Nm_s_per_rad * v
        e = cmd - motor_angle_rad
        if self._started:
            e_prev, v_prev = self._e_prev, self._v_prev
        else:
            e_prev, v_prev = e, kp * e
            self._started = True
        v_pd = b0 * e + b1 * e_prev - a1 * v_prev
        self._e_prev = e
        self._v_prev = v_pd
        integral = self._integral
        u = ff + v_pd + integral
        saturated = abs(u) > limit
        # Conditional integration: integrate unless saturated and the PD pushes further out.
        if integrate and not (saturated and v_pd * u > 0):
            integral = integral + v_pd * dt / tau_i
            # The integral alone never needs to exceed the torque range.
            integral = i_lo if i_lo > integral else integral
            self._integral = i_hi if i_hi < integral else integral
        u = neg_limit if neg_limit > u else u
        u = limit if limit < u else u
        return (u, cmd, phi, ratio_desired, ff, saturated)
