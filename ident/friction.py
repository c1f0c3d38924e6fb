"""Friction of the DH-CVT from datasets: input and output (spin-downs), reconfiguration (sweeps).

Input and output friction (report §4.8, §6.2 "decoupled friction models for input and output")
----------------------------------------------------------------------------------------------
In a coast-down the drill is off and the flywheel decelerates under friction. In the rigid limit
of the drive train (DESIGN §3), at a ratio r held fixed (load speed r·ω_f)::

    (J_in + r²·J_load)·ω̇_f = −T_in(ω_f) − r·T_out(r·ω_f)

with J_load the inertia turning at the load speed (load disc + fixed hemisphere). With
Coulomb + viscous laws T(ω) = F_c·sign(ω) + F_v·ω on each side this is, for ω_f > 0,
J·ω̇ = −C − V·ω with C = F_c,in + |r|·F_c,out and V = F_v,in + r²·F_v,out, whose solution
(α = C/J, β = V/J) is the closed-form coast-down::

    ω(t) = ω0·e^{−βt} − α·(1 − e^{−βt})/β
    θ(t) = θ0 + ω0·E1(t) − α·E2(t),    E1 = (1 − e^{−βt})/β,  E2 = (t − E1)/β

:func:`fit_coast_down` fits it to the *angle* record (unwrapped encoder counts): the residual is
the quantisation error itself (≈ Δ²/12 variance), nothing is differentiated. For a given β the
model is linear in (θ0, ω0, α), so β is found by a bounded 1-D search of the least-squares
residual (variable projection, Golub & Pereyra 1973). Only the part of each coast above
``min_speed_rad_per_s`` is used (2 rad/s by default, the plans' ratio-measurement threshold;
above the Stribeck region of the simulator, v_s = 0.5 rad/s, and of typical bearings).

Each coast k gives C_k = J_k·α_k and V_k = J_k·β_k, with J_k = J_in + r_k²·J_load from the
rig parameters recorded in the dataset (``meta['rig']['parameters']['drive_train']``) and r_k
the ratio *measured* from the two encoders over the coast, r_k ≈ Δθ_load/Δθ_flywheel (never the
commanded ratio: the hysteresis of the mechanism leaves the rig elsewhere, report §5.3; taken
as the least-squares slope of θ_load against θ_flywheel over the fitted window). Then
weighted least squares over the coasts: C_k = F_c,in + |r_k|·F_c,out, V_k = F_v,in +
r_k²·F_v,out. Output friction needs coasts at two or more different |r|.

Inertia where a known torque acts (issue 8)
-------------------------------------------
The drill's spin-ups in the same datasets give the inertias without CAD:
τ_drive = J_k·(ω̇ + α_k + β_k·ω) with the coast rates of the same ratio, and J_k = J_in +
r_k²·J_load (:func:`fit_spin_up_inertia`, :class:`InertiaEstimate`). The friction torques are
still scaled with the rig parameters' inertias; the identified ones are reported beside them.

Reconfiguration friction (report §2.2.3)
----------------------------------------
In the ``friction-sweep`` plan the motor runs at constant velocities ±v across the stroke. At
constant velocity the motor torque is friction plus the position-dependent gravity/compensator
residual g(θ): τ±(θ) = ±F(v) + g(θ). At equal motor positions, F(v) = (τ+(θ) − τ−(θ))/2 and
g(θ) = (τ+(θ) + τ−(θ))/2; F(v) is the stroke average, then fitted with F_c + F_v·v
(+ optional Stribeck (F_s − F_c)·exp(−(v/v_s)²)). Note that an asymmetric friction (F+ ≠ F−)
cannot be told from gravity this way: only their sum and g + (F+ − F−)/2 are identifiable.

All torques are at their own shaft: input at the flywheel, output at the load, reconfiguration
at the motor. Uncertainties: from the fits' covariance, inflated by the Birge ratio
(√χ²_red when > 1) so that scatter between coasts/velocities shows in the 95% intervals.

This module never reads a ``truth_`` column.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ident.encoder import counts_to_angle_rad
from ident.errors import DatasetError, IdentificationError, InvalidParameterError

__all__ = [
    "CoastDownFit",
    "FrictionEstimate",
    "FrictionFitWarning",
    "FrictionResult",
    "InertiaEstimate",
    "MIN_SPEED_DEFAULT_RAD_PER_S",
    "SweepLevel",
    "coast_down_angle_rad",
    "fit_coast_down",
    "fit_friction",
    "fit_friction_datasets",
    "fit_friction_sweep",
    "fit_spin_downs",
    "fit_spin_up_inertia",
    "windup_travel_rad",
]

#: Lowest flywheel speed used in a coast-down fit, rad/s (see module docstring).
MIN_SPEED_DEFAULT_RAD_PER_S = 2.0
#: Coasts whose measured |r| is below this count as "ratio zero" (dimensionless).
ZERO_RATIO_TOLERANCE = 0.05
#: Coasts whose slowest speed is above this fraction of the fastest cannot separate Coulomb from
#: viscous friction reliably (the curvature of ω(t) carries the split): a warning says so.
NARROW_SPEED_SPAN_FRACTION = 0.5
#: ``phase_index`` of the coast in the ``spin-down`` plan.
SPIN_DOWN_COAST_PHASE = 3
FRICTION_FORMAT = "dhcvt-friction"
FRICTION_FORMAT_VERSION = 1


class FrictionFitWarning(UserWarning):
    """A friction fit is weakly determined (few coasts, no spread of ratios, ...)."""


# --------------------------------------------------------------------------------------------
# Result objects
# --------------------------------------------------------------------------------------------


def _pair(x: Sequence[float]) -> tuple[float, float]:
    return (float(x[0]), float(x[1]))


@dataclass(frozen=True)
class FrictionEstimate:
    """A Coulomb + viscous (+ Stribeck) friction law at one shaft, with 95% intervals.

    T(ω) = sign(ω)·(F_c + F_s·exp(−(ω/v_s)²)) + F_v·ω (the simulator's convention: F_s is the
    static excess over Coulomb).

    Parameters
    ----------
    shaft : str
        ``"flywheel"``, ``"load"`` or ``"motor"``.
    coulomb_torque_Nm, viscous_Nm_s_per_rad : float
        F_c (N·m) and F_v (N·m·s/rad).
    coulomb_ci95, viscous_ci95 : (float, float)
        95% confidence intervals.
    coulomb_std, viscous_std : float
        Standard deviations.
    stribeck_torque_Nm, stribeck_velocity_rad_per_s : float or None
        F_s (N·m) and v_s (rad/s) if fitted.
    stribeck_ci95 : (float, float) or None
    n_points : int
        Number of coasts or sweep levels behind the estimate.
    residual_rms_Nm : float
        RMS residual of the final (torque-domain) fit, N·m.
    method : str
        How it was obtained.
    """

    shaft: str
    coulomb_torque_Nm: float
    viscous_Nm_s_per_rad: float
    coulomb_ci95: tuple[float, float]
    viscous_ci95: tuple[float, float]
    coulomb_std: float
    viscous_std: float
    n_points: int
    residual_rms_Nm: float
    method: str
    stribeck_torque_Nm: float | None = None
    stribeck_velocity_rad_per_s: float | None = None
    stribeck_ci95: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.shaft not in ("flywheel", "load", "motor"):
            raise InvalidParameterError(
                f"FrictionEstimate.shaft must be 'flywheel', 'load' or 'motor', got {self.shaft!r}"
            )
        for name in ("coulomb_torque_Nm", "viscous_Nm_s_per_rad"):
            if not math.isfinite(getattr(self, name)):
                raise InvalidParameterError(f"FrictionEstimate.{name} must be finite, got {getattr(self, name)!r}")

    def torque_Nm(self, velocity_rad_per_s: ArrayLike) -> np.ndarray:
        """Friction torque of the fitted law at the shaft velocity, N·m (odd in velocity)."""
        v = np.asarray(velocity_rad_per_s, dtype=float)
        level = np.full_like(v, self.coulomb_torque_Nm)
        if self.stribeck_torque_Nm is not None and self.stribeck_velocity_rad_per_s:
            level = level + self.stribeck_torque_Nm * np.exp(-((v / self.stribeck_velocity_rad_per_s) ** 2))
        return np.sign(v) * level + self.viscous_Nm_s_per_rad * v

    def to_json_dict(self) -> dict[str, Any]:
        """``coulomb_torque_Nm``, ``viscous_Nm_s_per_rad``, ``ci95`` and ``std`` of both, and more."""
        doc: dict[str, Any] = {
            "shaft": self.shaft,
            "coulomb_torque_Nm": self.coulomb_torque_Nm,
            "viscous_Nm_s_per_rad": self.viscous_Nm_s_per_rad,
            "ci95": {
                "coulomb_torque_Nm": list(self.coulomb_ci95),
                "viscous_Nm_s_per_rad": list(self.viscous_ci95),
            },
            "std": {"coulomb_torque_Nm": self.coulomb_std, "viscous_Nm_s_per_rad": self.viscous_std},
            "n_points": self.n_points,
            "residual_rms_Nm": self.residual_rms_Nm,
            "method": self.method,
        }
        if self.stribeck_torque_Nm is not None:
            doc["stribeck_torque_Nm"] = self.stribeck_torque_Nm
            doc["stribeck_velocity_rad_per_s"] = self.stribeck_velocity_rad_per_s
            if self.stribeck_ci95 is not None:
                doc["ci95"]["stribeck_torque_Nm"] = list(self.stribeck_ci95)
        return doc

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "FrictionEstimate":
        d = dict(d)
        for key in ("coulomb_ci95", "viscous_ci95"):
            d[key] = _pair(d[key])
        if d.get("stribeck_ci95") is not None:
            d["stribeck_ci95"] = _pair(d["stribeck_ci95"])
        return cls(**d)


@dataclass(frozen=True)
class CoastDownFit:
    """Closed-form fit of one coast-down (module docstring).

    Parameters
    ----------
    coulomb_decel_rad_per_s2 : float
        α = C/J, rad/s².
    viscous_rate_per_s : float
        β = V/J, 1/s.
    covariance : ((float, float), (float, float))
        Covariance of (α, β).
    speed_start_rad_per_s, speed_end_rad_per_s : float
        ω at the start and end of the fitted window (model values), rad/s.
    angle_start_rad : float
        θ0 of the fit, rad.
    t_start_s, t_end_s : float
        Fitted window, s.
    n_samples : int
    residual_rms_rad : float
        RMS angle residual, rad (≈ quantisation step/√12 for a good fit).
    direction : int
        +1 or −1: the sign of the flywheel velocity (the fit runs on direction·θ).
    ratio : float
        Measured ratio Δθ_load/Δθ_flywheel over the window (NaN if not measured).
    inertia_kg_m2 : float or None
        Effective inertia J_in + r²·J_load used to turn α, β into torques.
    run_index : int
        ``run_index`` of the spin-down plan (−1 if unknown).
    source : str
        Dataset path or label.
    """

    coulomb_decel_rad_per_s2: float
    viscous_rate_per_s: float
    covariance: tuple[tuple[float, float], tuple[float, float]]
    speed_start_rad_per_s: float
    speed_end_rad_per_s: float
    angle_start_rad: float
    t_start_s: float
    t_end_s: float
    n_samples: int
    residual_rms_rad: float
    direction: int = 1
    ratio: float = float("nan")
    inertia_kg_m2: float | None = None
    run_index: int = -1
    source: str = ""

    @property
    def coulomb_torque_Nm(self) -> float | None:
        """C = J·α (N·m at the flywheel), None without an inertia."""
        return None if self.inertia_kg_m2 is None else self.inertia_kg_m2 * self.coulomb_decel_rad_per_s2

    @property
    def viscous_Nm_s_per_rad(self) -> float | None:
        """V = J·β (N·m·s/rad at the flywheel), None without an inertia."""
        return None if self.inertia_kg_m2 is None else self.inertia_kg_m2 * self.viscous_rate_per_s

    def speed_rad_per_s(self, t_s: ArrayLike) -> np.ndarray:
        """The fitted ω(t) (signed), rad/s."""
        tau = np.asarray(t_s, dtype=float) - self.t_start_s
        e1, _ = _e1_e2(tau, self.viscous_rate_per_s)
        b = self.viscous_rate_per_s
        decay = np.exp(-b * tau)
        w = self.speed_start_rad_per_s * decay - self.coulomb_decel_rad_per_s2 * e1
        return self.direction * w

    def angle_rad(self, t_s: ArrayLike) -> np.ndarray:
        """The fitted θ(t) (signed), rad."""
        tau = np.asarray(t_s, dtype=float) - self.t_start_s
        return self.direction * coast_down_angle_rad(
            tau, self.angle_start_rad, self.speed_start_rad_per_s, self.coulomb_decel_rad_per_s2,
            self.viscous_rate_per_s,
        )

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["covariance"] = [list(r) for r in self.covariance]
        d["coulomb_torque_Nm"] = self.coulomb_torque_Nm
        d["viscous_Nm_s_per_rad"] = self.viscous_Nm_s_per_rad
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "CoastDownFit":
        d = {k: v for k, v in d.items() if k not in ("coulomb_torque_Nm", "viscous_Nm_s_per_rad")}
        d["covariance"] = tuple(_pair(r) for r in d["covariance"])
        return cls(**d)


@dataclass(frozen=True)
class SweepLevel:
    """Friction at one sweep velocity: half the difference of the two directions.

    Parameters
    ----------
    velocity_rad_per_s : float
        Mean |velocity| of the two directions, rad/s (motor shaft).
    friction_torque_Nm : float
        Stroke-averaged (τ+ − τ−)/2, N·m.
    std_Nm : float
        Standard deviation of the mean over position bins, N·m.
    n_bins : int
        Position bins common to both directions.
    """

    velocity_rad_per_s: float
    friction_torque_Nm: float
    std_Nm: float
    n_bins: int


@dataclass(frozen=True)
class InertiaEstimate:
    """Inertia identified where a known torque acts: the drill spinning the flywheel up.

    During a spin-up J_k·ω̇ = τ_drive − C_k − V_k·ω, so with the coast-down rates α_k = C_k/J_k
    and β_k = V_k/J_k of the same ratio, τ_drive = J_k·(ω̇ + α_k + β_k·ω): one parameter per
    spin-up by least squares, then J_k = J_in + r_k²·J_load over the spin-ups (issue 8: J no
    longer from CAD). The drive torque is the logged command limited by the drive source's
    torque-speed envelope, τ = min(τ_cmd, τ_lim·clip(1 − ω/ω_no-load, 0, 1)), with the rig
    parameters ``drive_torque_limit_Nm`` and ``drive_no_load_speed_rad_per_s`` (the
    simulator's drill model); ω, ω̇ from the Kalman/RTS smoother.

    Parameters
    ----------
    input_inertia_kg_m2 : float
        J_in (flywheel side), kg·m².
    input_ci95 : (float, float)
    load_inertia_kg_m2 : float or None
        J_load (turning at the load speed), kg·m²; None without spin-ups at two |r| levels.
    load_ci95 : (float, float) or None
    n_spin_ups : int
    relative_error : float
        ‖τ − J·g‖/‖τ‖ over all spin-up samples used.
    """

    input_inertia_kg_m2: float
    input_ci95: tuple[float, float]
    load_inertia_kg_m2: float | None
    load_ci95: tuple[float, float] | None
    n_spin_ups: int
    relative_error: float

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["input_ci95"] = list(self.input_ci95)
        d["load_ci95"] = None if self.load_ci95 is None else list(self.load_ci95)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "InertiaEstimate":
        d = dict(d)
        d["input_ci95"] = _pair(d["input_ci95"])
        d["load_ci95"] = None if d.get("load_ci95") is None else _pair(d["load_ci95"])
        return cls(**d)


@dataclass(frozen=True)
class FrictionResult:
    """Everything ``dhcvt fit friction DATASET...`` produces.

    Parameters
    ----------
    input, output, reconfiguration : FrictionEstimate or None
        At the flywheel, load and motor shafts.
    coast_downs : tuple of CoastDownFit
    sweep_levels : tuple of SweepLevel
    gravity_residual : tuple of (float, float)
        (motor angle rad, (τ+ + τ−)/2 N·m) from the sweeps: gravity/compensator residual plus
        any direction asymmetry of the friction.
    sources : tuple of str
        Datasets used.
    inertia : InertiaEstimate or None
        Identified from the spin-ups (``None`` without them or without the drill's no-load speed
        in the rig parameters). The friction torques above use the rig parameters' inertias.
    """

    input: FrictionEstimate | None
    output: FrictionEstimate | None
    reconfiguration: FrictionEstimate | None
    coast_downs: tuple[CoastDownFit, ...] = ()
    sweep_levels: tuple[SweepLevel, ...] = ()
    gravity_residual: tuple[tuple[float, float], ...] = ()
    sources: tuple[str, ...] = ()
    inertia: InertiaEstimate | None = None

    def to_json_dict(self) -> dict[str, Any]:
        """The friction document (``format`` ``dhcvt-friction``, version 1)."""

        def est(e: FrictionEstimate | None) -> dict[str, Any] | None:
            return None if e is None else e.to_json_dict()

        return {
            "format": FRICTION_FORMAT,
            "format_version": FRICTION_FORMAT_VERSION,
            "input": est(self.input),
            "output": est(self.output),
            "reconfiguration": est(self.reconfiguration),
            "units": {
                "input": "N·m and N·m·s/rad at the flywheel shaft",
                "output": "N·m and N·m·s/rad at the load shaft",
                "reconfiguration": "N·m and N·m·s/rad at the reconfiguration motor shaft",
            },
            "coast_downs": [c.to_dict() for c in self.coast_downs],
            "sweep_levels": [asdict(s) for s in self.sweep_levels],
            "gravity_residual": {
                "motor_angle_rad": [g[0] for g in self.gravity_residual],
                "torque_Nm": [g[1] for g in self.gravity_residual],
            },
            "sources": list(self.sources),
            "inertia": None if self.inertia is None else self.inertia.to_dict(),
        }

    @classmethod
    def from_json_dict(cls, doc: Mapping[str, Any]) -> "FrictionResult":
        if doc.get("format") != FRICTION_FORMAT:
            raise InvalidParameterError(
                f"friction document: key 'format' is {doc.get('format')!r}; expected {FRICTION_FORMAT!r}"
            )

        def est(d: Mapping[str, Any] | None, shaft: str) -> FrictionEstimate | None:
            if d is None:
                return None
            ci = d["ci95"]
            return FrictionEstimate(
                shaft=d.get("shaft", shaft),
                coulomb_torque_Nm=float(d["coulomb_torque_Nm"]),
                viscous_Nm_s_per_rad=float(d["viscous_Nm_s_per_rad"]),
                coulomb_ci95=_pair(ci["coulomb_torque_Nm"]),
                viscous_ci95=_pair(ci["viscous_Nm_s_per_rad"]),
                coulomb_std=float(d["std"]["coulomb_torque_Nm"]),
                viscous_std=float(d["std"]["viscous_Nm_s_per_rad"]),
                n_points=int(d["n_points"]),
                residual_rms_Nm=float(d["residual_rms_Nm"]),
                method=str(d["method"]),
                stribeck_torque_Nm=d.get("stribeck_torque_Nm"),
                stribeck_velocity_rad_per_s=d.get("stribeck_velocity_rad_per_s"),
                stribeck_ci95=_pair(ci["stribeck_torque_Nm"]) if "stribeck_torque_Nm" in ci else None,
            )

        g = doc.get("gravity_residual") or {"motor_angle_rad": [], "torque_Nm": []}
        return cls(
            input=est(doc.get("input"), "flywheel"),
            output=est(doc.get("output"), "load"),
            reconfiguration=est(doc.get("reconfiguration"), "motor"),
            coast_downs=tuple(CoastDownFit.from_dict(c) for c in doc.get("coast_downs", [])),
            sweep_levels=tuple(SweepLevel(**s) for s in doc.get("sweep_levels", [])),
            gravity_residual=tuple(zip(map(float, g["motor_angle_rad"]), map(float, g["torque_Nm"]))),
            sources=tuple(doc.get("sources", [])),
            inertia=None if doc.get("inertia") is None else InertiaEstimate.from_dict(doc["inertia"]),
        )

    def plot(self, path: str, **kwargs: Any) -> list[str]:
        """Save the friction figures next to ``path`` (see :mod:`ident.friction_figures`)."""
        from ident.friction_figures import save_friction_figures

        return save_friction_figures(self, path, **kwargs)


# --------------------------------------------------------------------------------------------
# Coast-down model and fit
# --------------------------------------------------------------------------------------------


def _e1_e2(t: np.ndarray, beta: float) -> tuple[np.ndarray, np.ndarray]:
    """E1 = (1 − e^{−βt})/β and E2 = (t − E1)/β, with their β → 0 limits t and t²/2."""
    t = np.asarray(t, dtype=float)
    x = beta * t
    if abs(beta) * float(np.max(np.abs(t), initial=0.0)) < 1e-4:
        # series: E1 = t(1 − x/2 + x²/6), E2 = t²(1/2 − x/6 + x²/24)
        e1 = t * (1.0 - x / 2.0 + x * x / 6.0)
        e2 = t * t * (0.5 - x / 6.0 + x * x / 24.0)
        return e1, e2
    e1 = -np.expm1(-x) / beta
    e2 = (t - e1) / beta
    return e1, e2


def coast_down_angle_rad(
    t_s: ArrayLike, angle0_rad: float, speed0_rad_per_s: float, coulomb_decel_rad_per_s2: float,
    viscous_rate_per_s: float,
) -> np.ndarray:
    """θ(t) = θ0 + ω0·E1(t) − α·E2(t) of a coast-down with J·ω̇ = −C − V·ω (module docstring).

    Parameters
    ----------
    t_s : array_like
        Time since the start of the coast, s.
    angle0_rad, speed0_rad_per_s : float
        θ0 (rad) and ω0 (rad/s, > 0) at t = 0.
    coulomb_decel_rad_per_s2 : float
        α = C/J, rad/s².
    viscous_rate_per_s : float
        β = V/J, 1/s.

    Returns
    -------
    numpy.ndarray
        Angle, rad (valid while ω(t) > 0).

    Examples
    --------
    >>> round(float(coast_down_angle_rad(2.0, 0.0, 10.0, 1.0, 0.0)), 12)  # 10·2 − 2²/2
    18.0
    """
    e1, e2 = _e1_e2(np.asarray(t_s, dtype=float), float(viscous_rate_per_s))
    return angle0_rad + speed0_rad_per_s * e1 - coulomb_decel_rad_per_s2 * e2


def _linear_part(tau: np.ndarray, theta: np.ndarray, beta: float) -> tuple[np.ndarray, float]:
    e1, e2 = _e1_e2(tau, beta)
    A = np.column_stack([np.ones_like(tau), e1, -e2])
    coef, *_ = np.linalg.lstsq(A, theta, rcond=None)
    r = theta - A @ coef
    return coef, float(r @ r)


def fit_coast_down(
    t_s: ArrayLike,
    angle_rad: ArrayLike,
    *,
    inertia_kg_m2: float | None = None,
    ratio: float = float("nan"),
    run_index: int = -1,
    source: str = "",
) -> CoastDownFit:
    """Fit the closed-form coast-down θ(t) = θ0 + ω0·E1 − α·E2 to an angle record.

    Parameters
    ----------
    t_s : array_like, shape (n_samples,)
        Sample times, s, strictly increasing.
    angle_rad : array_like, shape (n_samples,)
        Unwrapped, quantised flywheel angle, rad; the flywheel must not stop or reverse inside the
        window (cut the record above the Stribeck region first).
    inertia_kg_m2 : float or None
        Effective inertia, to express α and β as torques (C = J·α, V = J·β).
    ratio, run_index, source
        Stored in the result.

    Returns
    -------
    CoastDownFit

    Raises
    ------
    IdentificationError
        Fewer than 20 samples or no net motion.
    InvalidParameterError
        Bad shapes, NaN, time not increasing.

    Warns
    -----
    FrictionFitWarning
        β at its search bound, or a clearly negative α (the record is no free coast-down).
    """
    from scipy.optimize import minimize_scalar

    t = np.asarray(t_s, dtype=float)
    th = np.asarray(angle_rad, dtype=float)
    if t.ndim != 1 or th.shape != t.shape:
        raise InvalidParameterError(f"t_s and angle_rad must be 1-D of equal length, got {t.shape} and {th.shape}")
    if t.size < 20:
        raise IdentificationError(f"a coast-down fit needs at least 20 samples, got {t.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(th))):
        raise InvalidParameterError("t_s or angle_rad contains NaN or infinite values")
    if np.any(np.diff(t) <= 0):
        raise InvalidParameterError("t_s must be strictly increasing")
    direction = 1 if th[-1] >= th[0] else -1
    if th[-1] == th[0]:
        raise IdentificationError("the flywheel angle does not change over the coast-down window")
    y = direction * th
    tau = t - t[0]
    duration = float(tau[-1])
    # Search β on a log grid, then refine; β = 0 is tried too (pure Coulomb).
    beta_max = 50.0 / duration
    grid = np.concatenate(([0.0], np.geomspace(1e-4 / duration, beta_max, 60)))
    rss = np.array([_linear_part(tau, y, b)[1] for b in grid])
    k = int(np.argmin(rss))
    lo = grid[max(k - 1, 0)]
    hi = grid[min(k + 1, grid.size - 1)]
    beta = float(grid[k])
    if hi > lo:
        res = minimize_scalar(lambda b: _linear_part(tau, y, b)[1], bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-9 * max(hi, 1.0)})
        if res.fun <= rss[k]:
            beta = float(res.x)
    coef, rss_opt = _linear_part(tau, y, beta)
    theta0, omega0, alpha = (float(c) for c in coef)
    if beta >= 0.99 * beta_max:
        warnings.warn(
            f"coast-down fit {source or ''} ran into its bound on the viscous rate (β = {beta:.3g} 1/s, "
            f"bound 50/duration): the record does not look like a coast-down",
            FrictionFitWarning,
            stacklevel=2,
        )
    if alpha < 0 and alpha * duration < -0.01 * abs(omega0):
        warnings.warn(
            f"coast-down fit {source or ''} found a negative Coulomb deceleration (α = {alpha:.3g} rad/s²): "
            "is a drive torque still acting in the window?",
            FrictionFitWarning,
            stacklevel=2,
        )
    # Covariance of (θ0, ω0, α, β) from the Jacobian; ∂θ/∂β by central difference.
    e1, e2 = _e1_e2(tau, beta)
    h = max(1e-6, 1e-4 * beta)
    b_lo = max(beta - h, 0.0)
    b_hi = beta + h
    th_hi = coast_down_angle_rad(tau, theta0, omega0, alpha, b_hi)
    th_lo = coast_down_angle_rad(tau, theta0, omega0, alpha, b_lo)
    dtheta_dbeta = (th_hi - th_lo) / (b_hi - b_lo)
    J = np.column_stack([np.ones_like(tau), e1, -e2, dtheta_dbeta])
    dof = max(tau.size - 4, 1)
    s2 = rss_opt / dof
    cov4 = s2 * np.linalg.pinv(J.T @ J)
    cov = ((float(cov4[2, 2]), float(cov4[2, 3])), (float(cov4[3, 2]), float(cov4[3, 3])))
    w_end = omega0 * math.exp(-beta * duration) - alpha * float(e1[-1])
    return CoastDownFit(
        coulomb_decel_rad_per_s2=alpha,
        viscous_rate_per_s=beta,
        covariance=cov,
        speed_start_rad_per_s=omega0,
        speed_end_rad_per_s=float(w_end),
        angle_start_rad=theta0,
        t_start_s=float(t[0]),
        t_end_s=float(t[-1]),
        n_samples=int(t.size),
        residual_rms_rad=math.sqrt(rss_opt / tau.size),
        direction=direction,
        ratio=float(ratio),
        inertia_kg_m2=None if inertia_kg_m2 is None else float(inertia_kg_m2),
        run_index=int(run_index),
        source=str(source),
    )


# --------------------------------------------------------------------------------------------
# Datasets → coast-downs → input/output friction
# --------------------------------------------------------------------------------------------


def _column(ds: Any, name: str) -> np.ndarray:
    if name not in ds.data.columns:
        raise DatasetError(
            f"{ds.path}: column {name!r} missing; expected it in a {ds.experiment!r} dataset "
            f"(columns: {list(ds.data.columns)[:12]}...)"
        )
    return ds.data[name].to_numpy()


def _rig_value(ds: Any, section: str, key: str) -> float:
    params = ds.meta.get("rig", {}).get("parameters")
    where = f"{ds.path}/meta.json"
    if not isinstance(params, Mapping):
        raise DatasetError(f"{where}: key 'rig.parameters' missing; expected the rig parameters (for '{section}.{key}')")
    sec = params.get(section)
    if not isinstance(sec, Mapping) or key not in sec:
        raise DatasetError(f"{where}: key 'rig.parameters.{section}.{key}' missing; expected a number")
    value = sec[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise DatasetError(f"{where}: key 'rig.parameters.{section}.{key}' is {value!r}; expected a finite number")
    return float(value)


def _angle(ds: Any, encoder: str) -> np.ndarray:
    return counts_to_angle_rad(_column(ds, f"{encoder}_counts"), ds.counts_per_rev(encoder), ds.counter_bits(encoder))


def _contiguous(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges where mask is True."""
    m = np.concatenate(([False], mask.astype(bool), [False]))
    d = np.diff(m.astype(int))
    return list(zip(np.nonzero(d == 1)[0].tolist(), np.nonzero(d == -1)[0].tolist()))


def _window_speed(t: np.ndarray, th: np.ndarray, half_window: int) -> np.ndarray:
    """Speed by the angle difference over ±half_window samples (for window selection only)."""
    n = th.size
    i_lo = np.clip(np.arange(n) - half_window, 0, n - 1)
    i_hi = np.clip(np.arange(n) + half_window, 0, n - 1)
    return (th[i_hi] - th[i_lo]) / np.maximum(t[i_hi] - t[i_lo], 1e-12)


def coast_downs_of_dataset(
    ds: Any,
    *,
    min_speed_rad_per_s: float = MIN_SPEED_DEFAULT_RAD_PER_S,
    settle_s: float = 0.02,
) -> list[CoastDownFit]:
    """Fit every coast of a ``spin-down`` dataset (rows with ``phase_index`` = 3).

    Parameters
    ----------
    ds : ident.dataset.Dataset
        A spin-down dataset (columns ``t_s``, ``flywheel_counts``, ``load_counts``,
        ``phase_index``; ``run_index`` if present; rig parameters in ``meta.json``).
    min_speed_rad_per_s : float
        Only the part of a coast above this flywheel speed is fitted, rad/s.
    settle_s : float
        Skipped at the start of each coast (drill release, spring-damper transients), s.

    Returns
    -------
    list of CoastDownFit
        With the measured ratio and effective inertia J_in + r²·J_load.
    """
    t = _column(ds, "t_s").astype(float)
    phase = _column(ds, "phase_index")
    runs = ds.data["run_index"].to_numpy() if "run_index" in ds.data.columns else np.full(t.size, -1)
    th_f = _angle(ds, "flywheel")
    th_l = _angle(ds, "load")
    j_in = _rig_value(ds, "drive_train", "flywheel_inertia_kg_m2")
    j_load = _rig_value(ds, "drive_train", "load_inertia_kg_m2")
    params = ds.meta["rig"]["parameters"]
    j_load += float(params["drive_train"].get("fixed_hemisphere_inertia_kg_m2", 0.0))
    dt = float(np.median(np.diff(t)))
    speed = _window_speed(t, th_f, max(1, int(round(0.01 / dt))))
    fits: list[CoastDownFit] = []
    for start, stop in _contiguous(phase == SPIN_DOWN_COAST_PHASE):
        start += int(math.ceil(settle_s / dt))
        if stop - start < 20:
            continue
        fast = np.abs(speed[start:stop]) >= min_speed_rad_per_s
        if not fast[0]:
            continue
        end = start + (int(np.argmin(fast)) if not fast.all() else fast.size)
        if end - start < 20:
            continue
        sl = slice(start, end)
        # Ratio as the least-squares slope of θ_load against θ_flywheel over the window: every
        # sample counts, so single-count quantisation at the ends averages out.
        x = th_f[sl] - th_f[sl].mean()
        sxx = float(x @ x)
        ratio = float(x @ (th_l[sl] - th_l[sl].mean()) / sxx) if sxx > 0 else float("nan")
        j_eff = j_in + ratio * ratio * j_load
        fits.append(
            fit_coast_down(
                t[sl], th_f[sl], inertia_kg_m2=j_eff, ratio=ratio, run_index=int(runs[start]),
                source=str(ds.path),
            )
        )
    return fits


#: ``phase_index`` of the spin-up in the ``spin-down`` plan.
SPIN_DOWN_SPIN_UP_PHASE = 2


def _ls_ratio(th_f: np.ndarray, th_l: np.ndarray) -> float:
    x = th_f - th_f.mean()
    sxx = float(x @ x)
    return float(x @ (th_l - th_l.mean()) / sxx) if sxx > 0 else float("nan")


def fit_spin_up_inertia(
    datasets: Sequence[Any],
    coasts: Sequence[CoastDownFit],
    *,
    trim_s: float = 0.03,
    ratio_match: float = 0.02,
) -> InertiaEstimate | None:
    """Inertias from the drill spin-ups of spin-down datasets (see :class:`InertiaEstimate`).

    Parameters
    ----------
    datasets : sequence of ident.dataset.Dataset
        Spin-down datasets (``phase_index`` 2 rows with ``drive_torque_Nm`` > 0).
    coasts : sequence of CoastDownFit
        Their coast-down fits (rates α, β per ratio).
    trim_s : float
        Left out at both ends of a spin-up (drill engagement, smoother edges), s.
    ratio_match : float
        A spin-up uses the coasts whose measured ratio is within this of its own.

    Returns
    -------
    InertiaEstimate or None
        None when no dataset has spin-ups, coasts at a matching ratio and the drive envelope
        (``drive_torque_limit_Nm``, ``drive_no_load_speed_rad_per_s``) in its rig parameters.
    """
    from ident.velocity import smooth_velocity

    J_k, s_k, r_k = [], [], []
    num = den = 0.0
    resid2 = tau2 = 0.0
    for ds in datasets:
        params = ds.meta.get("rig", {}).get("parameters") or {}
        w_nl = params.get("drive_no_load_speed_rad_per_s")
        t_lim = params.get("drive_torque_limit_Nm")
        if not all(isinstance(x, (int, float)) and x > 0 for x in (w_nl, t_lim)):
            continue
        if "drive_torque_Nm" not in ds.data.columns:
            continue
        t = _column(ds, "t_s").astype(float)
        phase = _column(ds, "phase_index")
        cmd = ds.data["drive_torque_Nm"].to_numpy(dtype=float)
        th_f = _angle(ds, "flywheel")
        th_l = _angle(ds, "load")
        dt = float(np.median(np.diff(t)))
        trim = int(math.ceil(trim_s / dt))
        mine = [c for c in coasts if c.source == str(ds.path)]
        for start, stop in _contiguous((phase == SPIN_DOWN_SPIN_UP_PHASE) & (cmd > 0)):
            a, b = start + trim, stop - trim
            if b - a < 30:
                continue
            r = _ls_ratio(th_f[a:b], th_l[a:b])
            match = [c for c in mine if abs(c.ratio - r) <= ratio_match]
            if not match:
                continue
            alpha = float(np.mean([c.coulomb_decel_rad_per_s2 for c in match]))
            beta = float(np.mean([c.viscous_rate_per_s for c in match]))
            # smoother over the whole spin-up, evaluated inside the trimmed window
            _, w, acc = smooth_velocity(t[start:stop], th_f[start:stop], ds.counts_per_rev("flywheel"),
                                        jerk_psd_rad2_per_s5=1.0e4)
            w, acc = w[a - start:b - start], acc[a - start:b - start]
            # the command of sample k acts over [t_k, t_k+1): compare with the mid-interval state
            w_mid = 0.5 * (w[:-1] + w[1:])
            acc_mid = 0.5 * (acc[:-1] + acc[1:])
            # the drive source's envelope: the command arrives as commanded up to the available
            # torque, which falls linearly from the limit to zero at the no-load speed
            avail = float(t_lim) * np.clip(1.0 - np.abs(w_mid) / float(w_nl), 0.0, 1.0)
            tau = np.minimum(cmd[a:b - 1], avail)
            g = acc_mid + alpha + beta * w_mid
            gg = float(g @ g)
            if gg <= 0:
                continue
            j = float(g @ tau) / gg
            res = tau - j * g
            dof = max(res.size - 1, 1)
            J_k.append(j)
            s_k.append(math.sqrt(float(res @ res) / dof / gg))
            r_k.append(r)
            resid2 += float(res @ res)
            tau2 += float(tau @ tau)
    if not J_k:
        return None
    J = np.array(J_k)
    sJ = np.maximum(np.array(s_k), 1e-9 * np.abs(J))
    r2 = np.array(r_k) ** 2
    separate = float(r2.max() - r2.min()) >= 0.2
    X = np.column_stack([np.ones_like(J), r2]) if separate else np.ones((J.size, 1))
    theta, cov, dof, _ = _wls(X, J, sJ)
    tq = _t95(dof)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    j_in = float(theta[0])
    return InertiaEstimate(
        input_inertia_kg_m2=j_in,
        input_ci95=(j_in - tq * float(sd[0]), j_in + tq * float(sd[0])),
        load_inertia_kg_m2=float(theta[1]) if separate else None,
        load_ci95=(float(theta[1] - tq * sd[1]), float(theta[1] + tq * sd[1])) if separate else None,
        n_spin_ups=int(J.size),
        relative_error=math.sqrt(resid2 / tau2) if tau2 > 0 else float("nan"),
    )


def _wls(X: np.ndarray, y: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, float]:
    """WLS with covariance inflated by the Birge ratio; returns θ, cov, dof, residual RMS."""
    w = 1.0 / np.maximum(sigma, 1e-300)
    Xw, yw = X * w[:, None], y * w
    theta, *_ = np.linalg.lstsq(Xw, yw, rcond=None)
    cov = np.linalg.pinv(Xw.T @ Xw)
    r = y - X @ theta
    dof = X.shape[0] - X.shape[1]
    if dof > 0:
        chi2_red = float(((r * w) ** 2).sum()) / dof
        cov = cov * max(chi2_red, 1.0)
    return theta, cov, dof, float(np.sqrt(np.mean(r * r)))


def _t95(dof: int) -> float:
    from scipy.stats import t as student_t

    return float(student_t.ppf(0.975, dof)) if dof > 0 else 1.959963984540054


def fit_spin_downs(
    coasts: Sequence[CoastDownFit],
) -> tuple[FrictionEstimate, FrictionEstimate | None]:
    """Input (and, with two or more |r| levels, output) friction from fitted coast-downs.

    WLS of C_k = F_c,in + |r_k|·F_c,out and V_k = F_v,in + r_k²·F_v,out over the coasts
    (module docstring). Coasts with |r| < :data:`ZERO_RATIO_TOLERANCE` only inform the input.

    Returns
    -------
    (input, output)
        ``output`` is None when the measured ratios do not spread enough (a
        :class:`FrictionFitWarning` says so).
    """
    usable = [c for c in coasts if c.inertia_kg_m2 is not None and math.isfinite(c.ratio)]
    if not usable:
        raise IdentificationError("no coast-down with a measured ratio and an inertia to fit friction from")
    r = np.array([abs(c.ratio) for c in usable])
    J = np.array([c.inertia_kg_m2 for c in usable], dtype=float)
    C = J * np.array([c.coulomb_decel_rad_per_s2 for c in usable])
    V = J * np.array([c.viscous_rate_per_s for c in usable])
    sC = J * np.sqrt([max(c.covariance[0][0], 0.0) for c in usable])
    sV = J * np.sqrt([max(c.covariance[1][1], 0.0) for c in usable])
    # Floors so a perfectly quantised coast does not dominate: 1e-6 of the value.
    sC = np.maximum(sC, 1e-6 * np.abs(C) + 1e-15)
    sV = np.maximum(sV, 1e-6 * np.abs(V) + 1e-15)
    w_hi = max(abs(c.speed_start_rad_per_s) for c in usable)
    w_lo = min(abs(c.speed_end_rad_per_s) for c in usable)
    if w_lo > NARROW_SPEED_SPAN_FRACTION * w_hi:
        warnings.warn(
            f"the coast-downs only span {w_lo:.3g}…{w_hi:.3g} rad/s: Coulomb and viscous friction are "
            "nearly collinear there, so their split (and its interval) is unreliable; the total drag "
            "at those speeds is well determined. Let the flywheel coast further (spin-down option "
            "'coast_timeout_s') or start coasts at lower speeds",
            FrictionFitWarning,
            stacklevel=2,
        )
    levels = np.unique(np.round(r, 2))
    separate = levels.size >= 2 and float(r.max() - r.min()) >= 0.2
    if not separate and float(r.min()) >= ZERO_RATIO_TOLERANCE:
        raise IdentificationError(
            f"all coast-downs ran at |r| ≈ {float(r.mean()):.3g}: input and output friction cannot be "
            "separated; add coasts at ratio 0 or at other ratios (spin-down option 'ratios')"
        )
    if separate:
        XC = np.column_stack([np.ones_like(r), r])
        XV = np.column_stack([np.ones_like(r), r * r])
    else:
        keep = r < ZERO_RATIO_TOLERANCE
        r, C, V, sC, sV = r[keep], C[keep], V[keep], sC[keep], sV[keep]
        XC = XV = np.ones((r.size, 1))
        warnings.warn(
            "spin-downs at one |ratio| level only: output friction not identified (add coasts at "
            "fixed non-zero ratios)",
            FrictionFitWarning,
            stacklevel=2,
        )
    thC, covC, dofC, rmsC = _wls(XC, C, sC)
    thV, covV, dofV, rmsV = _wls(XV, V, sV)
    tC, tV = _t95(dofC), _t95(dofV)

    def estimate(i: int, shaft: str, method: str) -> FrictionEstimate:
        c, v = float(thC[i]), float(thV[i])
        sc, sv = math.sqrt(max(covC[i, i], 0.0)), math.sqrt(max(covV[i, i], 0.0))
        return FrictionEstimate(
            shaft=shaft,
            coulomb_torque_Nm=c,
            viscous_Nm_s_per_rad=v,
            coulomb_ci95=(c - tC * sc, c + tC * sc),
            viscous_ci95=(v - tV * sv, v + tV * sv),
            coulomb_std=sc,
            viscous_std=sv,
            n_points=int(r.size),
            residual_rms_Nm=rmsC,
            method=method,
        )

    inp = estimate(0, "flywheel", "coast-down closed-form fit on the flywheel angle; WLS over coasts")
    out = estimate(1, "load", "coast-downs at several measured ratios, C = F_c,in + |r|·F_c,out") if separate else None
    return inp, out


# --------------------------------------------------------------------------------------------
# Friction sweeps → reconfiguration friction
# --------------------------------------------------------------------------------------------


def windup_travel_rad(travel_rad: ArrayLike, torque_Nm: ArrayLike, *, bin_rad: float = 1.0,
                      fraction: float = 0.1) -> float:
    """Motor travel after a reversal until the torque has stopped winding up, rad.

    After a reversal the motor first takes up the backlash and winds up the compliance (belt,
    flex arm) until the contact friction has reversed: the torque climbs steeply with travel
    (≈ 20 rad of motor travel in the as-built simulator: 2·F_c/k_flex-arm·N plus the backlash).
    The torque is averaged in ``bin_rad`` bins of travel; the wind-up ends at the first bin
    after the steepest one whose slope |dτ/dθ| is below ``fraction`` of the steepest slope.

    Parameters
    ----------
    travel_rad : array_like
        |θ − θ_start| since the reversal, rad (non-decreasing).
    torque_Nm : array_like
        Motor torque, N·m.

    Returns
    -------
    float
        Travel to skip, rad (0 if no knee is visible: the slope never drops below the fraction).
    """
    s = np.asarray(travel_rad, dtype=float)
    tq = np.asarray(torque_Nm, dtype=float)
    if s.size < 4 or s[-1] < 4 * bin_rad:
        return 0.0
    edges = np.arange(0.0, s[-1] + bin_rad, bin_rad)
    idx = np.digitize(s, edges) - 1
    counts = np.bincount(idx, minlength=edges.size)
    sums = np.bincount(idx, weights=tq, minlength=edges.size)
    keep = counts > 0
    centres = (edges + 0.5 * bin_rad)[keep]
    means = sums[keep] / counts[keep]
    if means.size < 4:
        return 0.0
    slope = np.abs(np.gradient(means, centres))
    half = max(2, slope.size // 2)
    k_max = int(np.argmax(slope[:half]))
    after = np.nonzero(slope[k_max:] < fraction * slope[k_max])[0]
    if after.size == 0:
        return 0.0  # the slope never drops: no wind-up knee, nothing to skip
    return float(centres[k_max + after[0]] + 0.5 * bin_rad)


def _sweep_segments(
    ds: Any, *, skip_angle_rad: float, settle_s: float, velocity_tolerance: float
) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """(commanded velocity, motor angle, motor torque) of each constant-velocity stretch,
    without its start: the larger of ``settle_s``, ``skip_angle_rad`` of travel and the
    detected wind-up (:func:`windup_travel_rad`) plus one bin."""
    t = _column(ds, "t_s").astype(float)
    v_cmd = _column(ds, "motor_velocity_cmd_rad_per_s").astype(float)
    tau = _column(ds, "motor_torque_Nm").astype(float)
    th = _angle(ds, "motor")
    dt = float(np.median(np.diff(t)))
    # Constant, non-zero commanded velocity (to a relative tolerance) over a stretch.
    nonzero = np.abs(v_cmd) > 1e-9
    same = np.zeros(t.size, dtype=bool)
    same[1:] = np.abs(v_cmd[1:] - v_cmd[:-1]) <= 1e-6 * np.maximum(np.abs(v_cmd[1:]), 1e-9)
    segs = []
    for start, stop in _contiguous(nonzero & same):
        v = float(np.median(v_cmd[start:stop]))
        travel = np.abs(th[start:stop] - th[start])
        windup = windup_travel_rad(travel, tau[start:stop])
        skip_travel = max(skip_angle_rad, windup + 1.0 if windup > 0 else 0.0)
        a = start + max(int(math.ceil(settle_s / dt)), int(np.searchsorted(travel, skip_travel)))
        if stop - a < 20:
            continue
        # measured velocity must follow the command (no saturation, no stick-slip)
        w = _window_speed(t[a:stop], th[a:stop], max(1, int(round(0.02 / dt))))
        ok = np.abs(w - v) <= velocity_tolerance * abs(v)
        if ok.mean() < 0.5:
            continue
        segs.append((v, th[a:stop][ok], tau[a:stop][ok]))
    return segs


def _reconfiguration_levels(
    segs: list[tuple[float, np.ndarray, np.ndarray]], bin_width_rad: float
) -> tuple[list[SweepLevel], list[tuple[float, float]]]:
    speeds = sorted({round(abs(v), 9) for v, _, _ in segs})
    levels: list[SweepLevel] = []
    grav_num: dict[int, list[float]] = {}
    for speed in speeds:
        pos = [(th, tq) for v, th, tq in segs if v > 0 and round(abs(v), 9) == speed]
        neg = [(th, tq) for v, th, tq in segs if v < 0 and round(abs(v), 9) == speed]
        if not pos or not neg:
            continue
        th_p = np.concatenate([p[0] for p in pos])
        tq_p = np.concatenate([p[1] for p in pos])
        th_n = np.concatenate([n[0] for n in neg])
        tq_n = np.concatenate([n[1] for n in neg])
        lo = max(th_p.min(), th_n.min())
        hi = min(th_p.max(), th_n.max())
        if hi - lo < 2 * bin_width_rad:
            continue
        # Bins on a grid aligned to multiples of the width, shared by all velocity levels.
        edges = np.arange(math.floor(lo / bin_width_rad), math.ceil(hi / bin_width_rad) + 1) * bin_width_rad
        ip = np.digitize(th_p, edges)
        in_ = np.digitize(th_n, edges)
        diffs = []
        for b in range(1, edges.size):
            if edges[b - 1] < lo or edges[b] > hi:
                continue  # only bins both directions cover completely
            mp, mn = ip == b, in_ == b
            if mp.sum() < 3 or mn.sum() < 3:
                continue
            up, dn = float(tq_p[mp].mean()), float(tq_n[mn].mean())
            diffs.append(0.5 * (up - dn))
            key = int(math.floor(edges[b - 1] / bin_width_rad))
            grav_num.setdefault(key, []).append(0.5 * (up + dn))
        if len(diffs) < 2:
            continue
        d = np.array(diffs)
        levels.append(
            SweepLevel(
                velocity_rad_per_s=float(speed),
                friction_torque_Nm=float(d.mean()),
                std_Nm=float(d.std(ddof=1) / math.sqrt(d.size)),
                n_bins=int(d.size),
            )
        )
    gravity = sorted(((k + 0.5) * bin_width_rad, float(np.mean(v))) for k, v in grav_num.items())
    return levels, gravity


def fit_friction_sweep(
    levels: Sequence[SweepLevel], *, stribeck: bool = False
) -> FrictionEstimate:
    """Coulomb + viscous (+ Stribeck) law through the sweep levels F(v_j), at the motor shaft.

    F(v) = F_c + F_v·v (+ F_s·exp(−(v/v_s)²), v_s by a bounded 1-D search; needs ≥ 5 levels).
    """
    from scipy.optimize import minimize_scalar

    if len(levels) < 2:
        raise IdentificationError(
            f"reconfiguration friction needs sweeps at 2 or more velocities in both directions, got {len(levels)}"
        )
    v = np.array([lv.velocity_rad_per_s for lv in levels])
    F = np.array([lv.friction_torque_Nm for lv in levels])
    s = np.array([max(lv.std_Nm, 1e-9) for lv in levels])
    v_s = None
    if stribeck:
        if len(levels) < 5:
            raise IdentificationError(
                f"a Stribeck fit needs sweeps at 5 or more velocities, got {len(levels)} "
                "(friction-sweep option 'velocities_rad_per_s')"
            )

        def cost(log_vs: float) -> float:
            X = np.column_stack([np.ones_like(v), v, np.exp(-((v / math.exp(log_vs)) ** 2))])
            th, *_ = np.linalg.lstsq(X / s[:, None], F / s, rcond=None)
            return float((((F - X @ th) / s) ** 2).sum())

        res = minimize_scalar(cost, bounds=(math.log(v.min() / 10), math.log(v.max())), method="bounded")
        v_s = math.exp(float(res.x))
        X = np.column_stack([np.ones_like(v), v, np.exp(-((v / v_s) ** 2))])
    else:
        X = np.column_stack([np.ones_like(v), v])
    theta, cov, dof, rms = _wls(X, F, s)
    tq = _t95(dof)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    est = dict(
        shaft="motor",
        coulomb_torque_Nm=float(theta[0]),
        viscous_Nm_s_per_rad=float(theta[1]),
        coulomb_ci95=(float(theta[0] - tq * sd[0]), float(theta[0] + tq * sd[0])),
        viscous_ci95=(float(theta[1] - tq * sd[1]), float(theta[1] + tq * sd[1])),
        coulomb_std=float(sd[0]),
        viscous_std=float(sd[1]),
        n_points=len(levels),
        residual_rms_Nm=rms,
        method="constant-velocity sweeps, (τ+ − τ−)/2 at equal motor angles, WLS over velocities",
    )
    if v_s is not None:
        est.update(
            stribeck_torque_Nm=float(theta[2]),
            stribeck_velocity_rad_per_s=v_s,
            stribeck_ci95=(float(theta[2] - tq * sd[2]), float(theta[2] + tq * sd[2])),
        )
    return FrictionEstimate(**est)


# --------------------------------------------------------------------------------------------
# Entry point for datasets
# --------------------------------------------------------------------------------------------


def fit_friction(
    datasets: Iterable[Any],
    *,
    min_speed_rad_per_s: float = MIN_SPEED_DEFAULT_RAD_PER_S,
    coast_settle_s: float = 0.02,
    sweep_skip_angle_rad: float = 2.0,
    sweep_settle_s: float = 0.2,
    sweep_velocity_tolerance: float = 0.1,
    sweep_bin_width_rad: float = 2.0,
    stribeck: bool = False,
) -> FrictionResult:
    """Input, output and reconfiguration friction from ``spin-down`` and ``friction-sweep`` datasets.

    Parameters
    ----------
    datasets : iterable of ident.dataset.Dataset
        Read with :func:`ident.dataset.read_dataset`; other experiments raise.
    min_speed_rad_per_s : float
        Lowest flywheel speed used in a coast-down fit, rad/s.
    coast_settle_s : float
        Skipped at the start of each coast, s.
    sweep_skip_angle_rad, sweep_settle_s : float
        Skipped at the start of each constant-velocity stretch at least: motor travel (rad) and
        time (s); the detected wind-up of backlash and compliance (:func:`windup_travel_rad`)
        is skipped as well.
    sweep_velocity_tolerance : float
        Samples whose measured motor velocity is off the command by more than this fraction are
        left out.
    sweep_bin_width_rad : float
        Motor-angle bin width for pairing the two directions, rad.
    stribeck : bool
        Fit a Stribeck term to the reconfiguration sweeps (≥ 5 velocities).

    Returns
    -------
    FrictionResult
    """
    datasets = list(datasets)
    if not datasets:
        raise InvalidParameterError("fit_friction: no dataset given")
    coasts: list[CoastDownFit] = []
    segs: list[tuple[float, np.ndarray, np.ndarray]] = []
    sources = []
    for ds in datasets:
        sources.append(str(ds.path))
        if ds.experiment == "spin-down":
            coasts += coast_downs_of_dataset(ds, min_speed_rad_per_s=min_speed_rad_per_s, settle_s=coast_settle_s)
        elif ds.experiment == "friction-sweep":
            segs += _sweep_segments(
                ds, skip_angle_rad=sweep_skip_angle_rad, settle_s=sweep_settle_s,
                velocity_tolerance=sweep_velocity_tolerance,
            )
        else:
            raise DatasetError(
                f"{ds.path}/meta.json: experiment {ds.experiment!r}; expected 'spin-down' or 'friction-sweep'"
            )
    inp = out = rec = None
    inertia: InertiaEstimate | None = None
    levels: list[SweepLevel] = []
    gravity: list[tuple[float, float]] = []
    if any(ds.experiment == "spin-down" for ds in datasets):
        if not coasts:
            raise IdentificationError(
                f"no coast-down above {min_speed_rad_per_s} rad/s found in the spin-down datasets "
                "(phase_index 3 rows)"
            )
        inp, out = fit_spin_downs(coasts)
        inertia = fit_spin_up_inertia([ds for ds in datasets if ds.experiment == "spin-down"], coasts)
    if any(ds.experiment == "friction-sweep" for ds in datasets):
        levels, gravity = _reconfiguration_levels(segs, sweep_bin_width_rad)
        rec = fit_friction_sweep(levels, stribeck=stribeck)
    return FrictionResult(
        input=inp,
        output=out,
        reconfiguration=rec,
        coast_downs=tuple(coasts),
        sweep_levels=tuple(levels),
        gravity_residual=tuple(gravity),
        sources=tuple(sources),
        inertia=inertia,
    )


def fit_friction_datasets(
    paths: Iterable[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    figures: bool = True,
    **options: Any,
) -> tuple[FrictionResult, dict[str, Any]]:
    """Read datasets (without their ``truth_`` columns), fit them, write the friction JSON.

    The document is :meth:`FrictionResult.to_json_dict` plus ``warnings`` (the fit's warnings,
    which are also re-issued) and, with ``figures``, ``figures`` (paths saved next to ``out``
    by :func:`ident.friction_figures.save_friction_figures`).

    Parameters
    ----------
    paths : iterable of path-like
        ``spin-down`` and ``friction-sweep`` dataset directories.
    out : path-like
        JSON document to write (atomically: temporary file, then rename).
    figures : bool
        Save the figures.
    **options
        Passed to :func:`fit_friction`.

    Returns
    -------
    (FrictionResult, dict)
        The result and the document written.
    """
    import json

    from ident.dataset import read_dataset

    datasets = [read_dataset(p).without_truth() for p in paths]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = fit_friction(datasets, **options)
    for w in caught:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    doc = result.to_json_dict()
    doc["warnings"] = [str(w.message) for w in caught]
    target = Path(out)
    target.parent.mkdir(parents=True, exist_ok=True)
    if figures:
        from ident.friction_figures import save_friction_figures

        doc["figures"] = save_friction_figures(result, target, datasets)
    tmp = target.with_name(target.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2, allow_nan=True) + "\n", encoding="utf-8")
    os.replace(tmp, target)
    return result, doc
