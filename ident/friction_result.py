"""Friction fit results: estimates with 95 % intervals, coast-down fits, sweep levels, inertias.

The JSON document written by ``dhcvt fit friction`` (format ``dhcvt-friction``) is
:meth:`FrictionResult.to_dict`; the models behind the numbers are described in
:mod:`dhcvt.ident.coast_down`, :mod:`dhcvt.ident.spin_up_inertia` and
:mod:`dhcvt.ident.reconfiguration_sweep`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from dhcvt.ident.coast_down_model import _e1_e2, coast_down_angle_rad
from dhcvt.ident.errors import InvalidParameterError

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
    def from_dict(cls, d: Mapping[str, Any]) -> FrictionEstimate:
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
    measured : str
        ``'angle'`` (fitted on the encoder angle) or ``'speed'`` (on a speed channel).
    residual_rms_rad_per_s : float or None
        RMS speed residual of a ``'speed'`` fit, rad/s.
    deceleration_rms_fraction : float or None
        RMS of J·(−ω̇) − (C + V·ω) over the coast as a fraction of the mean J·(−ω̇), with ω̇
        measured (:func:`dhcvt.ident.coast_down.deceleration_rms_fraction`).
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
    measured: str = "angle"
    residual_rms_rad_per_s: float | None = None
    deceleration_rms_fraction: float | None = None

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
    def from_dict(cls, d: Mapping[str, Any]) -> CoastDownFit:
        d = {k: v for k, v in d.items() if k not in ("coulomb_torque_Nm", "viscous_Nm_s_per_rad")}
        d["covariance"] = tuple(_pair(r) for r in d["covariance"])
        return cls(**d)


@dataclass(frozen=True)
class SweepLevel:
    """Friction at one sweep velocity: half the difference of the two directions.

    Parameters
    ----------
    velocity_rad_per_s : float
        Mean absolute velocity of the two directions, rad/s (motor shaft).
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
    spin-up by least squares, then J_k = J_in + r_k²·J_load over the spin-ups (J no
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
    def from_dict(cls, d: Mapping[str, Any]) -> InertiaEstimate:
        d = dict(d)
        d["input_ci95"] = _pair(d["input_ci95"])
        d["load_ci95"] = None if d.get("load_ci95") is None else _pair(d["load_ci95"])
        return cls(**d)


@dataclass(frozen=True)
class RateEstimate:
    """Friction per unit inertia, from coasts whose inertia is not known.

    A coast-down alone identifies α = F_c/J and β = F_v/J (J·ω̇ = −F_c − F_v·ω): the torques
    need J, from a rig file or from spin-ups with a logged drive torque.

    Parameters
    ----------
    coulomb_decel_rad_per_s2 : float
        F_c/J, rad/s².
    viscous_rate_per_s : float
        F_v/J, 1/s.
    coulomb_ci95, viscous_ci95 : (float, float)
        95 % intervals.
    n_points : int
        Coasts behind the estimate.
    """

    coulomb_decel_rad_per_s2: float
    viscous_rate_per_s: float
    coulomb_ci95: tuple[float, float]
    viscous_ci95: tuple[float, float]
    n_points: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "coulomb_decel_rad_per_s2": self.coulomb_decel_rad_per_s2,
            "viscous_rate_per_s": self.viscous_rate_per_s,
            "ci95": {"coulomb_decel_rad_per_s2": list(self.coulomb_ci95),
                     "viscous_rate_per_s": list(self.viscous_ci95)},
            "n_points": self.n_points,
            "note": "no inertia known: only F_c/J and F_v/J are identified (F_c = J·α, F_v = J·β); give "
                    "drive_train.flywheel_inertia_kg_m2 in a rig file or log spin-ups with the drive torque",
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RateEstimate:
        return cls(float(d["coulomb_decel_rad_per_s2"]), float(d["viscous_rate_per_s"]),
                   _pair(d["ci95"]["coulomb_decel_rad_per_s2"]), _pair(d["ci95"]["viscous_rate_per_s"]),
                   int(d["n_points"]))


#: Where the inertia that scales the friction torques came from (``--inertia``).
INERTIA_SOURCES = ("rig", "identified", "none")


@dataclass(frozen=True)
class InertiaChoice:
    """Which inertia scaled the friction torques, with the other one beside it.

    Parameters
    ----------
    source : str
        ``'rig'`` (rig file or dataset), ``'identified'`` (spin-ups with a logged drive torque)
        or ``'none'`` (neither: only F_c/J, F_v/J, :class:`RateEstimate`).
    input_inertia_kg_m2 : float or None
        J_in the torques were scaled with, kg·m².
    rig_input_inertia_kg_m2, identified_input_inertia_kg_m2 : float or None
        The rig's and the identified J_in, kg·m² (None where not available).
    reason : str
        Why this source (the ``--inertia`` choice, or what was missing).
    """

    source: str
    input_inertia_kg_m2: float | None
    rig_input_inertia_kg_m2: float | None
    identified_input_inertia_kg_m2: float | None
    reason: str

    def __post_init__(self) -> None:
        if self.source not in INERTIA_SOURCES:
            raise InvalidParameterError(f"InertiaChoice.source must be one of {INERTIA_SOURCES}, got {self.source!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> InertiaChoice:
        return cls(**{k: d[k] for k in ("source", "input_inertia_kg_m2", "rig_input_inertia_kg_m2",
                                        "identified_input_inertia_kg_m2", "reason")})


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
        in the rig parameters).
    inertia_used : InertiaChoice or None
        Which inertia scaled the torques above (rig or identified), the other beside it.
    input_per_inertia : RateEstimate or None
        F_c/J and F_v/J of the input, when no inertia was known (``input`` is then None).
    """

    input: FrictionEstimate | None
    output: FrictionEstimate | None
    reconfiguration: FrictionEstimate | None
    coast_downs: tuple[CoastDownFit, ...] = ()
    sweep_levels: tuple[SweepLevel, ...] = ()
    gravity_residual: tuple[tuple[float, float], ...] = ()
    sources: tuple[str, ...] = ()
    inertia: InertiaEstimate | None = None
    inertia_used: InertiaChoice | None = None
    input_per_inertia: RateEstimate | None = None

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
            "inertia_used": None if self.inertia_used is None else self.inertia_used.to_dict(),
            "input_per_inertia": None if self.input_per_inertia is None else self.input_per_inertia.to_dict(),
        }

    @classmethod
    def from_json_dict(cls, doc: Mapping[str, Any]) -> FrictionResult:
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
            gravity_residual=tuple(zip(map(float, g["motor_angle_rad"]), map(float, g["torque_Nm"]), strict=True)),
            sources=tuple(doc.get("sources", [])),
            inertia=None if doc.get("inertia") is None else InertiaEstimate.from_dict(doc["inertia"]),
            inertia_used=None if doc.get("inertia_used") is None else InertiaChoice.from_dict(doc["inertia_used"]),
            input_per_inertia=(None if doc.get("input_per_inertia") is None
                               else RateEstimate.from_dict(doc["input_per_inertia"])),
        )

    def plot(self, path: str, **kwargs: Any) -> list[str]:
        """Save the friction figures next to ``path`` (see :mod:`ident.friction_figures`)."""
        from dhcvt.ident.friction_figures import save_friction_figures

        return save_friction_figures(self, path, **kwargs)


