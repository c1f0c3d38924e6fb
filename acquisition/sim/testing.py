"""A deliberately simple motor-angle PD and an open-loop runner, for simulator tests and benchmarks.

This is not the ratio controller (``acquisition.control``); it only moves the reconfiguration
motor along a given angle profile through the Rig protocol, reading the motor *encoder*, so
that tests can sweep the mechanism and look at the hysteresis that emerges.

Examples
--------
>>> import numpy as np
>>> from dhcvt.acquisition.rig_params import load_rig_params
>>> from dhcvt.acquisition.sim import SimRig
>>> rig = SimRig(load_rig_params("as-built"), encoder_noise=False)
>>> cmd = np.linspace(0.0, 20.0, 2000)               # motor angle profile, rad
>>> log = run_motor_angle_profile(rig, cmd)
>>> bool(abs(log["motor_angle_rad"][-1] - 20.0) < 1.0)  # friction leaves a lag of < 1 rad
True
"""

from __future__ import annotations

import math

import numpy as np

from dhcvt.acquisition.rig import EncoderSpec, RigCommand


class MotorAnglePD:
    """PD on the reconfiguration motor angle from its encoder counts (backward-difference D).

    u = K_p·(θ_cmd − θ) − K_d·Δθ/Δt, θ from counts (raw counters read as signed, unwrapped).

    Parameters
    ----------
    spec : EncoderSpec
        The motor encoder.
    dt_s : float
        Control period, s.
    kp_Nm_per_rad, kd_Nm_s_per_rad : float
        Gains at the motor shaft. The defaults place the loop at ≈250 rad/s on the reflected
        inertia of the shipped rigs (3.9e-6 kg·m²).
    """

    def __init__(
        self, spec: EncoderSpec, dt_s: float, kp_Nm_per_rad: float = 0.3, kd_Nm_s_per_rad: float = 1.5e-3
    ) -> None:
        self.spec = spec
        self.dt_s = float(dt_s)
        self.kp_Nm_per_rad = float(kp_Nm_per_rad)
        self.kd_Nm_s_per_rad = float(kd_Nm_s_per_rad)
        self.reset()

    def reset(self) -> None:
        self._last_raw: int | None = None
        self._count = 0
        self._last_angle: float | None = None

    def angle_rad(self, raw_counts: int) -> float:
        """Unwrapped motor angle from a raw (wrapping, unsigned) counter value, rad."""
        mod = 1 << self.spec.counter_bits
        if self._last_raw is None:
            c = int(raw_counts)
            self._count = c - mod if c >= mod // 2 else c
        else:
            d = (int(raw_counts) - self._last_raw) % mod
            if d >= mod // 2:
                d -= mod
            self._count += d
        self._last_raw = int(raw_counts)
        return self._count * 2.0 * math.pi / self.spec.counts_per_rev

    def torque_Nm(self, motor_angle_cmd_rad: float, raw_counts: int) -> float:
        """Motor torque for this period, N·m."""
        theta = self.angle_rad(raw_counts)
        omega = 0.0 if self._last_angle is None else (theta - self._last_angle) / self.dt_s
        self._last_angle = theta
        return self.kp_Nm_per_rad * (motor_angle_cmd_rad - theta) - self.kd_Nm_s_per_rad * omega


def run_motor_angle_profile(
    rig,
    motor_angle_cmd_rad: np.ndarray,
    *,
    drive_torque_Nm: np.ndarray | float = 0.0,
    controller: MotorAnglePD | None = None,
    truth_keys: tuple[str, ...] = ("motor_angle_rad", "sphere_angle_rad", "ratio"),
) -> dict[str, np.ndarray]:
    """Track a motor angle profile (one value per control period) with :class:`MotorAnglePD`.

    Returns arrays of shape (n_samples,): ``t_s``, ``motor_angle_cmd_rad``, ``motor_counts``,
    ``flywheel_counts``, ``load_counts`` and each of ``truth_keys``, sampled at the start of
    each period.
    """
    cmd = np.asarray(motor_angle_cmd_rad, dtype=float)
    if cmd.ndim != 1:
        raise ValueError(f"motor_angle_cmd_rad must have shape (n_samples,), got {cmd.shape}")
    drive = np.broadcast_to(np.asarray(drive_torque_Nm, dtype=float), cmd.shape)
    pd = controller or MotorAnglePD(rig.encoders["motor"], rig.control_period_s)
    n = cmd.shape[0]
    out: dict[str, np.ndarray] = {k: np.empty(n) for k in ("t_s", *truth_keys)}
    counts = {k: np.empty(n, dtype=np.int64) for k in ("motor_counts", "flywheel_counts", "load_counts")}
    for k in range(n):
        s = rig.read()
        u = pd.torque_Nm(cmd[k], s.motor_counts)
        rig.write(RigCommand(motor_torque_Nm=u, drive_torque_Nm=float(drive[k])))
        out["t_s"][k] = s.t_s
        counts["motor_counts"][k] = s.motor_counts
        counts["flywheel_counts"][k] = s.flywheel_counts
        counts["load_counts"][k] = s.load_counts
        for key in truth_keys:
            out[key][k] = s.truth[key]
        rig.advance()
    out["motor_angle_cmd_rad"] = cmd
    out.update(counts)
    return out


def triangle_profile(n_samples: int, amplitude: float, period_samples: int, *, offset: float = 0.0,
                     decay_per_period: float = 0.0, min_fraction: float = 0.0) -> np.ndarray:
    """Triangle wave 0 → +A → −A → 0 … of shape (n_samples,), amplitude optionally decaying
    linearly by ``decay_per_period`` (fraction of A per period, floored at ``min_fraction``)."""
    k = np.arange(n_samples)
    ph = (k / period_samples) % 1.0
    tri = np.where(ph < 0.25, 4 * ph, np.where(ph < 0.75, 2 - 4 * ph, 4 * ph - 4))
    scale = np.maximum(min_fraction, 1.0 - decay_per_period * k / period_samples)
    return offset + amplitude * scale * tri
