"""Physical parameters of the DH-CVT rig: frozen, validated, loaded from TOML files with units in the keys.

Two parameter sets ship with the package (``acquisition/rigs/*.toml``):

``as-built``
    The rig as measured in report §5.3: friction at the input drains 350 rpm in ≈1.5 s at
    ratio 0 (report fig. 5.5).
``as-simulated``
    The report's original assumption (§4.7.3): negligible input friction, the friction acting
    after the transmission only, ≈25 s of load motion from 10.42 J.

Every key of a file is required; a missing, unknown or bad key raises
:class:`acquisition.errors.RigParameterError` naming the file and the key, e.g.::

    RigParameterError: my_rig.toml: key 'drive_train.flywheel_inertia_kg_m2' must be > 0, got -1.0

Examples
--------
>>> p = load_rig_params("as-built")
>>> p.drive_train.flywheel_inertia_kg_m2
0.0155
>>> p.encoders["load"].counts_per_rev
2000
>>> load_rig_params("as-built").parameter_hash() == p.parameter_hash()
True
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dhcvt.acquisition.errors import RigParameterError
from dhcvt.acquisition.rig import ENCODER_NAMES, EncoderSpec
from dhcvt.ident.kinematics import MotorToSphere, RatioMap

RIGS_DIR = Path(__file__).resolve().parent / "rigs"
SHIPPED_RIGS = ("as-built", "as-simulated")
STANDARD_GRAVITY_M_PER_S2 = 9.80665


def _bounds(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False) -> dict:
    return {"lo": lo, "hi": hi, "lo_open": lo_open}


def _validate(obj: Any) -> None:
    """Check every float/int field of a parameter dataclass against its ``bounds`` metadata."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        b = f.metadata.get("bounds")
        if b is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise RigParameterError(f"key '{f.name}' must be a number, got {value!r}")
        if not math.isfinite(value):
            raise RigParameterError(f"key '{f.name}' must be finite, got {value!r}")
        lo, hi = b["lo"], b["hi"]
        if lo is not None:
            if b["lo_open"] and not value > lo:
                raise RigParameterError(f"key '{f.name}' must be > {lo}, got {value!r}")
            if not b["lo_open"] and not value >= lo:
                raise RigParameterError(f"key '{f.name}' must be >= {lo}, got {value!r}")
        if hi is not None and not value <= hi:
            raise RigParameterError(f"key '{f.name}' must be <= {hi}, got {value!r}")


POS = _bounds(0.0, lo_open=True)
NONNEG = _bounds(0.0)


@dataclass(frozen=True)
class FrictionParams:
    """Smooth Coulomb + viscous + Stribeck friction on one shaft (report §3.3.3, §4.8).

    The friction torque that *opposes* a shaft velocity ω is::

        τ_f(ω) = (F_c + F_s·exp(−(ω/v_s)²))·tanh(ω/v_ε) + b·ω

    Parameters
    ----------
    coulomb_torque_Nm : float
        F_c, Coulomb level in N·m (≥ 0).
    viscous_Nm_s_per_rad : float
        b, viscous coefficient in N·m·s/rad (≥ 0).
    stribeck_torque_Nm : float
        F_s, extra static torque above the Coulomb level at standstill, N·m (≥ 0).
    stribeck_velocity_rad_per_s : float
        v_s, Stribeck velocity in rad/s (> 0).
    smoothing_velocity_rad_per_s : float
        v_ε, velocity of the tanh smoothing of the sign function in rad/s (> 0); keeps the ODE
        smooth enough to integrate explicitly.
    """

    coulomb_torque_Nm: float = field(default=0.0, metadata={"bounds": NONNEG})
    viscous_Nm_s_per_rad: float = field(default=0.0, metadata={"bounds": NONNEG})
    stribeck_torque_Nm: float = field(default=0.0, metadata={"bounds": NONNEG})
    stribeck_velocity_rad_per_s: float = field(default=1.0, metadata={"bounds": POS})
    smoothing_velocity_rad_per_s: float = field(default=0.01, metadata={"bounds": POS})

    def __post_init__(self) -> None:
        _validate(self)

    def torque_Nm(self, velocity_rad_per_s: float) -> float:
        """Friction torque opposing ``velocity_rad_per_s`` (odd in the velocity), N·m."""
        v = float(velocity_rad_per_s)
        level = self.coulomb_torque_Nm + self.stribeck_torque_Nm * math.exp(
            -((v / self.stribeck_velocity_rad_per_s) ** 2)
        )
        return level * math.tanh(v / self.smoothing_velocity_rad_per_s) + self.viscous_Nm_s_per_rad * v

    @property
    def is_lossless(self) -> bool:
        return self.coulomb_torque_Nm == 0 and self.viscous_Nm_s_per_rad == 0 and self.stribeck_torque_Nm == 0

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> FrictionParams:
        return _section_from_mapping(cls, d, "friction", "<dict>")


@dataclass(frozen=True)
class DriveTrainParams:
    """Reduced drive train of report fig. 3.6: flywheel → CVT (transformer r) → fixed hemisphere → load.

    The CVT is a power-conserving transformer with modulus r (ω_out = r·ω_in, τ_in = −r·τ_out,
    report §4.1). As in report §3.1.5, stiff spring-dampers decouple the states: one between
    the transformer output port and the fixed hemisphere, one between the hemisphere and the
    load disc. In the rigid limit the lossless dynamics reduce to eq. 4.1.

    Parameters
    ----------
    flywheel_inertia_kg_m2 : float
        I_f, total flywheel-side inertia, 0.0155 kg·m² (report §3.3.2, table A.1).
    load_inertia_kg_m2 : float
        I_l, load disc, 6.3e-4 kg·m² (report eq. 3.2).
    fixed_hemisphere_inertia_kg_m2 : float
        J_hs1 referred to the load side. The report (eq. 3.5) finds it takes 1.68 J against the
        load's 7.52 J over the same motion, so the default is 6.3e-4·1.68/7.52 kg·m².
    transformer_stiffness_Nm_per_rad, transformer_damping_Nm_s_per_rad : float
        Spring-damper between the transformer port and the fixed hemisphere (load side).
    output_stiffness_Nm_per_rad, output_damping_Nm_s_per_rad : float
        Spring-damper between the fixed hemisphere and the load disc.
    """

    flywheel_inertia_kg_m2: float = field(default=0.0155, metadata={"bounds": POS})
    load_inertia_kg_m2: float = field(default=6.3e-4, metadata={"bounds": POS})
    fixed_hemisphere_inertia_kg_m2: float = field(default=6.3e-4 * 1.68 / 7.52, metadata={"bounds": POS})
    transformer_stiffness_Nm_per_rad: float = field(default=1000.0, metadata={"bounds": POS})
    transformer_damping_Nm_s_per_rad: float = field(default=0.5, metadata={"bounds": NONNEG})
    output_stiffness_Nm_per_rad: float = field(default=1000.0, metadata={"bounds": POS})
    output_damping_Nm_s_per_rad: float = field(default=1.0, metadata={"bounds": NONNEG})

    def __post_init__(self) -> None:
        _validate(self)

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> DriveTrainParams:
        return _section_from_mapping(cls, d, "drive_train", "<dict>")


@dataclass(frozen=True)
class ReconfigurationParams:
    """Reconfiguration mechanism (report §2.2.3, §3.4, table A.2) and its contact friction.

    Chain: motor + gearbox inertia → 1:35 gearbox with backlash → belt 4.9/28.22 mm (compliant
    or rigid) → lever 0.12 m → flex arm (compliant) → 4.5 kg mobile sphere frame, pulled by
    gravity and the 1800 N/m gravity compensator, with LuGre friction (Canudas de Wit et al.
    1995) at the sphere contact and rail whose level follows the contact normal force: a factor
    (1 + a·sin φ) along the stroke and (1 + β·T) with the lever load T (N·m). The
    lever/belt pulley inertia is tiny against its springs, so the belt and flex-arm
    compliances act in series (:meth:`transmission_stiffness_Nm_per_rad`).

    The sphere angle φ is the lever angle; angles on the lever side are motor angle divided by
    :meth:`reduction` (= 35·28.22/4.9 ≈ 201.57).

    Gravity torque on the lever is −m·g·L·cos φ (lever horizontal at φ = 0); the compensator
    spring gives k_gc·L_gc²·(φ_gc − φ), with φ_gc set so gravity is balanced exactly at
    ``gravity_balance_sphere_angle_rad``.
    """

    motor_inertia_kg_m2: float = field(default=2.12e-6, metadata={"bounds": POS})
    gearbox_inertia_kg_m2: float = field(default=1.7692e-7, metadata={"bounds": NONNEG})
    gearbox_ratio: float = field(default=35.0, metadata={"bounds": POS})
    gearbox_backlash_rad: float = field(default=0.03, metadata={"bounds": NONNEG})
    belt_motor_pulley_radius_m: float = field(default=0.0049, metadata={"bounds": POS})
    belt_lever_pulley_radius_m: float = field(default=0.02822, metadata={"bounds": POS})
    belt_stiffness_N_per_m: float = field(default=7.5e6, metadata={"bounds": POS})
    belt_rigid: bool = False
    lever_pulley_inertia_kg_m2: float = field(default=3.45035e-6, metadata={"bounds": NONNEG})
    lever_length_m: float = field(default=0.12, metadata={"bounds": POS})
    frame_mass_kg: float = field(default=4.5, metadata={"bounds": POS})
    flex_arm_stiffness_Nm_per_rad: float = field(default=2000.0, metadata={"bounds": POS})
    transmission_damping_Nm_s_per_rad: float = field(default=3.0, metadata={"bounds": NONNEG})
    gravity_m_per_s2: float = field(default=STANDARD_GRAVITY_M_PER_S2, metadata={"bounds": NONNEG})
    gravity_compensator_stiffness_N_per_m: float = field(default=1800.0, metadata={"bounds": NONNEG})
    gravity_compensator_arm_m: float = field(default=0.12, metadata={"bounds": POS})
    gravity_balance_sphere_angle_rad: float = field(default=0.8712735655310914, metadata={"bounds": _bounds(0.0, math.pi / 2)})
    lugre_stiffness_Nm_per_rad: float = field(default=5000.0, metadata={"bounds": POS})
    lugre_damping_Nm_s_per_rad: float = field(default=30.0, metadata={"bounds": NONNEG})
    lugre_viscous_Nm_s_per_rad: float = field(default=5.0, metadata={"bounds": NONNEG})
    lugre_coulomb_torque_Nm: float = field(default=32.0, metadata={"bounds": NONNEG})
    lugre_static_torque_Nm: float = field(default=36.0, metadata={"bounds": NONNEG})
    lugre_stribeck_velocity_rad_per_s: float = field(default=0.01, metadata={"bounds": POS})
    contact_force_angle_gain: float = field(default=0.3, metadata={"bounds": _bounds(-0.9, 10.0)})
    contact_force_load_gain_per_Nm: float = field(default=0.004, metadata={"bounds": _bounds(-0.1, 0.1)})
    motor_coulomb_torque_Nm: float = field(default=0.002, metadata={"bounds": NONNEG})
    motor_viscous_Nm_s_per_rad: float = field(default=1e-5, metadata={"bounds": NONNEG})
    motor_smoothing_velocity_rad_per_s: float = field(default=1.0, metadata={"bounds": POS})
    motor_torque_limit_Nm: float = field(default=0.6, metadata={"bounds": POS})
    end_stop_stiffness_Nm_per_rad: float = field(default=1.0e4, metadata={"bounds": POS})
    end_stop_damping_Nm_s_per_rad: float = field(default=20.0, metadata={"bounds": NONNEG})

    def __post_init__(self) -> None:
        _validate(self)
        if not isinstance(self.belt_rigid, bool):
            raise RigParameterError(f"key 'belt_rigid' must be true or false, got {self.belt_rigid!r}")
        if self.lugre_static_torque_Nm < self.lugre_coulomb_torque_Nm:
            raise RigParameterError(
                "key 'lugre_static_torque_Nm' must be >= 'lugre_coulomb_torque_Nm' "
                f"({self.lugre_coulomb_torque_Nm!r}), got {self.lugre_static_torque_Nm!r}"
            )

    # --- derived quantities -------------------------------------------------------------------
    def belt_ratio(self) -> float:
        """Lever pulley over motor pulley radius (28.22/4.9), dimensionless."""
        return self.belt_lever_pulley_radius_m / self.belt_motor_pulley_radius_m

    def reduction(self) -> float:
        """Motor angle per sphere angle: gearbox ratio × belt ratio (35·28.22/4.9 ≈ 201.57)."""
        return self.gearbox_ratio * self.belt_ratio()

    def frame_inertia_kg_m2(self) -> float:
        """Frame as a point mass on the lever plus the lever pulley: m·L² + J_pulley, kg·m²."""
        return self.frame_mass_kg * self.lever_length_m**2 + self.lever_pulley_inertia_kg_m2

    def motor_side_inertia_kg_m2(self) -> float:
        """Motor + gearbox inertia at the motor shaft, kg·m²."""
        return self.motor_inertia_kg_m2 + self.gearbox_inertia_kg_m2

    def belt_rotational_stiffness_Nm_per_rad(self) -> float:
        """Belt stiffness seen at the lever pulley: C_tb·R_lever², N·m/rad (∞ if rigid)."""
        if self.belt_rigid:
            return math.inf
        return self.belt_stiffness_N_per_m * self.belt_lever_pulley_radius_m**2

    def transmission_stiffness_Nm_per_rad(self) -> float:
        """Belt and flex arm in series, at the lever (sphere-angle) side, N·m/rad."""
        kb = self.belt_rotational_stiffness_Nm_per_rad()
        kf = self.flex_arm_stiffness_Nm_per_rad
        return kf if math.isinf(kb) else kb * kf / (kb + kf)

    def backlash_at_lever_rad(self) -> float:
        """Half-gap of the gearbox backlash referred to the lever: backlash / belt ratio, rad."""
        return self.gearbox_backlash_rad / self.belt_ratio()

    def reflected_inertia_at_motor_kg_m2(self) -> float:
        """All reconfiguration inertia seen at the motor shaft (rigid chain), kg·m².

        J = J_m + J_gb + (m·L² + J_pulley)/N², N = :meth:`reduction` (table A.2).
        """
        return self.motor_side_inertia_kg_m2() + self.frame_inertia_kg_m2() / self.reduction() ** 2

    def compensator_neutral_sphere_angle_rad(self) -> float:
        """φ_gc: sphere angle at which the compensator spring would be relaxed, rad."""
        kL = self.gravity_compensator_stiffness_N_per_m * self.gravity_compensator_arm_m**2
        if kL == 0:
            return self.gravity_balance_sphere_angle_rad
        m_g_L = self.frame_mass_kg * self.gravity_m_per_s2 * self.lever_length_m
        return self.gravity_balance_sphere_angle_rad + m_g_L * math.cos(self.gravity_balance_sphere_angle_rad) / kL

    def gravity_residual_torque_at_lever_Nm(self, sphere_angle_rad: float) -> float:
        """Torque of gravity plus compensator spring on the lever at φ, N·m (positive raises φ).

        τ = −m·g·L·cos φ + k_gc·L_gc²·(φ_gc − φ).
        """
        phi = float(sphere_angle_rad)
        kL = self.gravity_compensator_stiffness_N_per_m * self.gravity_compensator_arm_m**2
        m_g_L = self.frame_mass_kg * self.gravity_m_per_s2 * self.lever_length_m
        return -m_g_L * math.cos(phi) + kL * (self.compensator_neutral_sphere_angle_rad() - phi)

    def gravity_residual_torque_at_motor_Nm(self, sphere_angle_rad: float) -> float:
        """Static motor-shaft torque that holds the frame at φ against gravity minus the compensator.

        The feed-forward term of the ratio controller (Bonilla 2016): τ_ff = −τ_res(φ)/N with
        τ_res from :meth:`gravity_residual_torque_at_lever_Nm` and N = :meth:`reduction`
        (lossless gearbox and belt). Zero at ``gravity_balance_sphere_angle_rad``.
        """
        return -self.gravity_residual_torque_at_lever_Nm(sphere_angle_rad) / self.reduction()

    def contact_force_scale(self, sphere_angle_rad: float, lever_torque_Nm: float = 0.0) -> float:
        """Friction level factor from the contact normal force, (1 + a·sin φ)·max(0.2, 1 + β·T)."""
        return (1.0 + self.contact_force_angle_gain * math.sin(float(sphere_angle_rad))) * max(
            0.2, 1.0 + self.contact_force_load_gain_per_Nm * float(lever_torque_Nm)
        )

    def frame_mode_rad_per_s(self) -> float:
        """Natural frequency of motor inertia against frame inertia through the transmission, rad/s."""
        N = self.reduction()
        jm = self.motor_side_inertia_kg_m2() * N**2
        jf = self.frame_inertia_kg_m2()
        return math.sqrt(self.transmission_stiffness_Nm_per_rad() * (jm + jf) / (jm * jf))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ReconfigurationParams:
        return _section_from_mapping(cls, d, "reconfiguration", "<dict>")


_TOP_SCALARS = {
    "control_period_s": POS,
    "ratio_min": _bounds(),
    "ratio_max": _bounds(),
    "sphere_angle_min_rad": _bounds(0.0, math.pi / 2, lo_open=True),
    "sphere_angle_max_rad": _bounds(0.0, math.pi / 2, lo_open=True),
    "max_flywheel_speed_rad_per_s": POS,
    "drive_torque_limit_Nm": POS,
    "drive_no_load_speed_rad_per_s": POS,
    "encoder_noise_std_counts": NONNEG,
}


@dataclass(frozen=True)
class RigParams:
    """Everything the simulator needs and a controller may know about the rig.

    Build from a file with :func:`load_rig_params`; vary with :func:`dataclasses.replace`.

    Parameters
    ----------
    name : str
        Parameter set name ('as-built', 'as-simulated', or the user's).
    description : str
        Free text: where the numbers come from.
    control_period_s : float
        Control period, s (1 kHz: 0.001).
    physics_steps_per_control : int
        Physics sub-steps per control period (≥ 10, i.e. ≥ 10 kHz physics).
    ratio_min, ratio_max : float
        Usable ratio range for the controllers (−3.5, 3.5; report §3.1.6).
    sphere_angle_min_rad, sphere_angle_max_rad : float
        Mechanical end stops of the sphere angle, rad (15°, 65°).
    max_flywheel_speed_rad_per_s : float
        Overspeed limit for the run loop's interlock, rad/s.
    drive_torque_limit_Nm : float
        Largest drive (hand-drill) torque at the flywheel shaft, N·m.
    drive_no_load_speed_rad_per_s : float
        No-load speed of the drive torque source, rad/s: the torque it can deliver falls
        linearly from ``drive_torque_limit_Nm`` at rest to zero there; commands inside that
        envelope are applied as given.
    encoder_noise_std_counts : float
        Standard deviation of the encoder read noise in counts (used when noise is enabled).
    drive_train, input_friction, output_friction, reconfiguration
        See the section classes.
    ratio_map : RatioMap
        Eq. 5.1.
    motor_to_sphere : MotorToSphere
        Nominal, rigid motor → sphere relation (what an uncompensated controller assumes).
    encoders : dict[str, EncoderSpec]
        'flywheel', 'load' (2000 counts/rev, report B.2), 'motor'.
    """

    name: str
    description: str
    control_period_s: float
    physics_steps_per_control: int
    ratio_min: float
    ratio_max: float
    sphere_angle_min_rad: float
    sphere_angle_max_rad: float
    max_flywheel_speed_rad_per_s: float
    drive_torque_limit_Nm: float
    drive_no_load_speed_rad_per_s: float
    encoder_noise_std_counts: float
    drive_train: DriveTrainParams
    input_friction: FrictionParams
    output_friction: FrictionParams
    reconfiguration: ReconfigurationParams
    ratio_map: RatioMap
    motor_to_sphere: MotorToSphere
    encoders: dict[str, EncoderSpec]

    def __post_init__(self) -> None:
        for key, b in _TOP_SCALARS.items():
            _validate_scalar(key, getattr(self, key), b)
        if not isinstance(self.name, str) or not self.name:
            raise RigParameterError(f"key 'name' must be a non-empty string, got {self.name!r}")
        n = self.physics_steps_per_control
        if isinstance(n, bool) or not isinstance(n, int) or n < 10:
            raise RigParameterError(f"key 'physics_steps_per_control' must be an int >= 10, got {n!r}")
        if not self.ratio_min < self.ratio_max:
            raise RigParameterError(
                f"key 'ratio_min' ({self.ratio_min!r}) must be < 'ratio_max' ({self.ratio_max!r})"
            )
        if not self.sphere_angle_min_rad < self.sphere_angle_max_rad:
            raise RigParameterError("key 'sphere_angle_min_rad' must be < 'sphere_angle_max_rad'")
        rmin, rmax = (float(v) for v in self.ratio_map.ratio((self.sphere_angle_min_rad, self.sphere_angle_max_rad)))
        if not (rmin <= self.ratio_min and self.ratio_max <= rmax):
            raise RigParameterError(
                f"keys 'ratio_min'/'ratio_max' ({self.ratio_min}, {self.ratio_max}) must lie within the ratio "
                f"range of the end stops ({rmin:.3f}, {rmax:.3f})"
            )
        missing = [k for k in ENCODER_NAMES if k not in self.encoders]
        if missing:
            raise RigParameterError(f"key 'encoders' lacks {missing}; expected {list(ENCODER_NAMES)}")

    @property
    def physics_dt_s(self) -> float:
        """Physics step, s."""
        return self.control_period_s / self.physics_steps_per_control

    def to_dict(self) -> dict[str, Any]:
        """Plain, JSON-serialisable nested dict; the same layout as the TOML files."""
        d: dict[str, Any] = {"name": self.name, "description": self.description}
        d["control_period_s"] = self.control_period_s
        d["physics_steps_per_control"] = self.physics_steps_per_control
        for key in _TOP_SCALARS:
            d[key] = getattr(self, key)
        d["drive_train"] = self.drive_train.to_dict()
        d["input_friction"] = self.input_friction.to_dict()
        d["output_friction"] = self.output_friction.to_dict()
        d["reconfiguration"] = self.reconfiguration.to_dict()
        d["ratio_map"] = self.ratio_map.to_dict()
        d["motor_to_sphere"] = dataclasses.asdict(self.motor_to_sphere)
        d["encoders"] = {k: dataclasses.asdict(v) for k, v in sorted(self.encoders.items())}
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, source: str = "<dict>") -> RigParams:
        """Inverse of :meth:`to_dict`; ``source`` names the origin in error messages."""
        return _rig_params_from_mapping(d, source)

    def parameter_hash(self) -> str:
        """Stable SHA-256 (hex, first 16 digits) of :meth:`to_dict` as canonical JSON."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


# --- loading --------------------------------------------------------------------------------

def _validate_scalar(key: str, value: Any, b: dict) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RigParameterError(f"key '{key}' must be a number, got {value!r}")
    if not math.isfinite(value):
        raise RigParameterError(f"key '{key}' must be finite, got {value!r}")
    lo, hi = b["lo"], b["hi"]
    if lo is not None and ((b["lo_open"] and not value > lo) or (not b["lo_open"] and not value >= lo)):
        raise RigParameterError(f"key '{key}' must be {'>' if b['lo_open'] else '>='} {lo}, got {value!r}")
    if hi is not None and not value <= hi:
        raise RigParameterError(f"key '{key}' must be <= {hi}, got {value!r}")


def _section_from_mapping(cls: type, d: Any, section: str, source: str) -> Any:
    """Build one section dataclass from a mapping: every field required, no unknown keys."""
    if not isinstance(d, Mapping):
        raise RigParameterError(f"{source}: key '{section}' must be a table, got {type(d).__name__}")
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(d) - set(names))
    if unknown:
        raise RigParameterError(
            f"{source}: unknown key '{section}.{unknown[0]}'; expected one of {names}"
        )
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in d:
            raise RigParameterError(f"{source}: missing key '{section}.{f.name}'")
        value = d[f.name]
        if f.type in ("float", float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        kwargs[f.name] = value
    try:
        return cls(**kwargs)
    except RigParameterError as exc:
        msg = str(exc)
        if msg.startswith("key '"):
            msg = f"key '{section}." + msg[len("key '"):]
        raise RigParameterError(f"{source}: {msg}") from None
    except (TypeError, ValueError) as exc:
        raise RigParameterError(f"{source}: table '{section}': {exc}") from None


def _rig_params_from_mapping(d: Mapping[str, Any], source: str) -> RigParams:
    if not isinstance(d, Mapping):
        raise RigParameterError(f"{source}: expected a table of rig parameters, got {type(d).__name__}")
    sections = {
        "drive_train": DriveTrainParams,
        "input_friction": FrictionParams,
        "output_friction": FrictionParams,
        "reconfiguration": ReconfigurationParams,
        "ratio_map": RatioMap,
        "motor_to_sphere": MotorToSphere,
    }
    top = ["name", "description", "control_period_s", "physics_steps_per_control", *_TOP_SCALARS]
    expected = [*top, *sections, "encoders"]
    unknown = sorted(set(d) - set(expected))
    if unknown:
        raise RigParameterError(f"{source}: unknown key '{unknown[0]}'; expected one of {expected}")
    kwargs: dict[str, Any] = {}
    for key in top:
        if key not in d:
            raise RigParameterError(f"{source}: missing key '{key}'")
        value = d[key]
        if key in _TOP_SCALARS and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        kwargs[key] = value
    for key, cls in sections.items():
        if key not in d:
            raise RigParameterError(f"{source}: missing key '{key}'")
        kwargs[key] = _section_from_mapping(cls, d[key], key, source)
    if "encoders" not in d:
        raise RigParameterError(f"{source}: missing key 'encoders'")
    enc = d["encoders"]
    if not isinstance(enc, Mapping):
        raise RigParameterError(f"{source}: key 'encoders' must be a table")
    unknown = sorted(set(enc) - set(ENCODER_NAMES))
    if unknown:
        raise RigParameterError(f"{source}: unknown key 'encoders.{unknown[0]}'; expected {list(ENCODER_NAMES)}")
    encoders = {}
    for name in ENCODER_NAMES:
        if name not in enc:
            raise RigParameterError(f"{source}: missing key 'encoders.{name}'")
        spec = enc[name]
        if not isinstance(spec, Mapping):
            raise RigParameterError(f"{source}: key 'encoders.{name}' must be a table")
        for k in ("counts_per_rev", "counter_bits"):
            if k not in spec:
                raise RigParameterError(f"{source}: missing key 'encoders.{name}.{k}'")
        extra = sorted(set(spec) - {"counts_per_rev", "counter_bits"})
        if extra:
            raise RigParameterError(f"{source}: unknown key 'encoders.{name}.{extra[0]}'")
        try:
            encoders[name] = EncoderSpec(counts_per_rev=spec["counts_per_rev"], counter_bits=spec["counter_bits"])
        except ValueError as exc:
            raise RigParameterError(f"{source}: key 'encoders.{name}': {exc}") from None
    kwargs["encoders"] = encoders
    try:
        return RigParams(**kwargs)
    except RigParameterError as exc:
        raise RigParameterError(f"{source}: {exc}") from None


def load_rig_params(spec: str | os.PathLike[str]) -> RigParams:
    """Load rig parameters: a shipped set ('as-built', 'as-simulated') or a TOML file path.

    Raises
    ------
    RigParameterError
        The file is missing or not TOML, or a key is missing, unknown or bad; the message names
        the file and the key.
    """
    if isinstance(spec, str) and spec in SHIPPED_RIGS:
        path = RIGS_DIR / f"{spec}.toml"
    else:
        path = Path(spec)
        if not path.exists() and isinstance(spec, str) and not spec.endswith(".toml"):
            raise RigParameterError(
                f"{spec}: not a shipped rig {list(SHIPPED_RIGS)} and no such file"
            )
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise RigParameterError(f"{path}: cannot read rig parameter file ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RigParameterError(f"{path}: not valid TOML ({exc})") from None
    return _rig_params_from_mapping(data, str(path))


# --- disc geometry (report eq. 3.2, eq. 3.6) ------------------------------------------------

def disc_inertia_kg_m2(density_kg_per_m3: float, thickness_m: float, outer_radius_m: float, inner_radius_m: float) -> float:
    """Inertia of an annular disc, I = ½·π·ρ·h·(r_o⁴ − r_i⁴) (report eq. 3.2 and 3.6), kg·m²."""
    return 0.5 * math.pi * density_kg_per_m3 * thickness_m * (outer_radius_m**4 - inner_radius_m**4)


def disc_mass_kg(density_kg_per_m3: float, thickness_m: float, outer_radius_m: float, inner_radius_m: float) -> float:
    """Mass of an annular disc, m = ρ·π·h·(r_o² − r_i²) (report eq. 3.6), kg."""
    return math.pi * density_kg_per_m3 * thickness_m * (outer_radius_m**2 - inner_radius_m**2)


def disc_thickness_for_inertia_m(inertia_kg_m2: float, density_kg_per_m3: float, outer_radius_m: float, inner_radius_m: float) -> float:
    """Thickness that gives a disc inertia, h = 2·I/(π·ρ·(r_o⁴ − r_i⁴)) (report eq. 3.6), m."""
    return 2.0 * inertia_kg_m2 / (math.pi * density_kg_per_m3 * (outer_radius_m**4 - inner_radius_m**4))


def kinetic_energy_J(inertia_kg_m2: float, velocity_rad_per_s: float) -> float:
    """E = ½·I·ω² (report eq. 3.4), J."""
    return 0.5 * inertia_kg_m2 * velocity_rad_per_s**2


__all__ = [
    "DriveTrainParams",
    "FrictionParams",
    "RIGS_DIR",
    "ReconfigurationParams",
    "RigParams",
    "SHIPPED_RIGS",
    "disc_inertia_kg_m2",
    "disc_mass_kg",
    "disc_thickness_for_inertia_m",
    "kinetic_energy_J",
    "load_rig_params",
]
