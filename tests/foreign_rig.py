"""An independent, simplified DH-CVT written for the tests (not the project's simulator).

What it is, in its own equations:

* **drive train**: a rigid, power-conserving transformer of modulus r between a flywheel (J_F)
  and a load (J_L): ω_L = r·ω_F, so the kinetic energy ½(J_F + r²J_L)ω_F² changes only by
  the drive's and the friction's power::

      (J_F + r²·J_L)·ω̇_F = τ_drive − T_in(ω_F) − r·T_out(r·ω_F) − J_L·r·ṙ·ω_F

  with T(ω) = F_c·tanh(ω/ω_ε) + F_v·ω on each shaft (no Stribeck term);
* **ratio**: the eq. 5.1 form with its *own* constants (X, r_fr below), from the sphere angle;
* **reconfiguration**: the motor follows its reference through a first-order servo
  (time constant TAU_MOTOR_S); the sphere angle lags the nominal x = θ_m/N by a rate-independent
  Bouc-Wen variable (Bouc 1967, Wen 1976, n = 1, β = γ): dz = dx − (β|dx|·z + γ·dx·|z|),
  φ = φ0 + x − z, so |z| ≤ 1/(β + γ) = Z_MAX_RAD (a loop 2·Z_MAX_RAD wide) — not a play
  operator, not the simulator's LuGre mechanism;
* **sensors**: quadrature counts, floor(θ·cpr/2π), flywheel and load counters (32 bit) from a
  random start, a **16-bit** motor counter zeroed at homing that wraps (negative angles at once); columns named as a 20-sim 4C export
  would name them (``"time"``, ``"DHCVT\\ENC_FLY"``, ...), no plan columns, no rig parameters.

:func:`write_log` writes the CSV; the truth (true angles, ratio, sphere angle) comes back as a
dict for the checks only.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

J_F = 0.021            # kg m², flywheel
J_L = 0.0009           # kg m², load side
FC_IN, FV_IN = 0.22, 0.0035      # N m, N m s/rad (flywheel shaft)
FC_OUT, FV_OUT = 0.15, 0.002     # N m, N m s/rad (load shaft)
OMEGA_EPS = 0.01       # rad/s, tanh smoothing of the Coulomb sign
X_PLANETARY = 3.2
R_FIXED = 0.93
REDUCTION = 180.0      # motor angle per sphere angle
Z_MAX_RAD = 0.025      # Bouc-Wen lag bound, rad of sphere angle (≈1.43°)
TAU_MOTOR_S = 0.04
CPR = {"flywheel": 2500, "load": 2500, "motor": 4096}
BITS = {"flywheel": 32, "load": 32, "motor": 16}
DT_S = 0.001
SUBSTEPS = 5
COLUMNS = {"flywheel": "DHCVT\\ENC_FLY", "load": "DHCVT\\ENC_LOAD", "motor": "DHCVT\\ENC_MOT",
           "ref": "Controller\\MOT_REF", "drive": "Drill\\TQ_DRIVE"}


def ratio_of(phi):
    return (-R_FIXED**2 * (1 + X_PLANETARY) + X_PLANETARY * np.tan(phi)) / R_FIXED**2


def phi_of(r):
    return np.arctan((np.asarray(r, float) * R_FIXED**2 + R_FIXED**2 * (1 + X_PLANETARY)) / X_PLANETARY)


PHI0 = float(phi_of(0.0))


def motor_ref_for_ratio(r):
    """Nominal motor reference (rad) for a ratio: what a controller without compensation sends."""
    return REDUCTION * (phi_of(r) - PHI0)


def simulate(t_s, motor_ref_rad, drive=None, *, speed_target=None):
    """Integrate the model; ``drive(t, ω)`` gives the drive torque, or a PI holds ``speed_target``."""
    n = t_s.size
    h = DT_S / SUBSTEPS
    beta = gamma = 0.5 / Z_MAX_RAD
    th_m = float(motor_ref_rad[0])
    x_prev = th_m / REDUCTION
    z = 0.0
    w = th_f = th_l = 0.0
    integ = 0.0
    out = {k: np.empty(n) for k in ("th_f", "th_l", "th_m", "phi", "r", "w_f", "tau")}
    r_prev = ratio_of(PHI0 + x_prev - z)
    for k in range(n):
        if speed_target is not None:
            e = speed_target - w
            integ += e * DT_S
            tau = float(np.clip(0.2 * e + 1.0 * integ, 0.0, 3.0))
        else:
            tau = float(drive(t_s[k], w))
        out["th_f"][k], out["th_l"][k], out["th_m"][k] = th_f, th_l, th_m
        out["phi"][k] = PHI0 + th_m / REDUCTION - z
        out["r"][k] = r_prev
        out["w_f"][k], out["tau"][k] = w, tau
        for _ in range(SUBSTEPS):
            th_m += h * (motor_ref_rad[k] - th_m) / TAU_MOTOR_S
            x = th_m / REDUCTION
            dx = x - x_prev
            x_prev = x
            z += dx - (beta * abs(dx) * z + gamma * dx * abs(z))
            r = ratio_of(PHI0 + x - z)
            r_dot = (r - r_prev) / h
            r_prev = r
            wl = r * w
            t_in = FC_IN * math.tanh(w / OMEGA_EPS) + FV_IN * w
            t_out = FC_OUT * math.tanh(wl / OMEGA_EPS) + FV_OUT * wl
            acc = (tau - t_in - r * t_out - J_L * r * r_dot * w) / (J_F + r * r * J_L)
            w += h * acc
            th_f += h * w
            th_l += h * r * w
    return out


def _counts(theta, name, rng):
    # flywheel and load counters start anywhere; the motor counter is zeroed at homing
    start = 0 if name == "motor" else int(rng.integers(0, 2 ** BITS[name]))
    raw = np.floor(theta * CPR[name] / (2 * math.pi)).astype(np.int64) + start
    return np.mod(raw, 2 ** BITS[name])


def write_log(path, t_s, motor_ref_rad, sim, rng):
    """Write the 20-sim-style CSV log (quoted header, comment line) of a simulation."""
    cols = {
        "time": t_s,
        COLUMNS["flywheel"]: _counts(sim["th_f"], "flywheel", rng),
        COLUMNS["load"]: _counts(sim["th_l"], "load", rng),
        COLUMNS["motor"]: _counts(sim["th_m"], "motor", rng),
        COLUMNS["ref"]: motor_ref_rad,
        COLUMNS["drive"]: sim["tau"],
    }
    names = list(cols)
    lines = ["# 20-sim 4C log export (test model)", ",".join(f'"{c}"' for c in names)]
    for row in zip(*cols.values(), strict=True):
        lines.append(",".join(repr(float(v)) if not isinstance(v, (np.integer, int)) else str(int(v)) for v in row))
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def map_text(experiment: str) -> str:
    """The user's column map for these logs (on the 20-sim 4C preset)."""
    return f'''preset = "20sim-4c"

[experiment]
name = "{experiment}"

[encoders.flywheel]
source = 'ENC_FLY'
counts_per_rev = {CPR["flywheel"]}

[encoders.load]
source = 'ENC_LOAD'
counts_per_rev = {CPR["load"]}

[encoders.motor]
source = 'ENC_MOT'
counts_per_rev = {CPR["motor"]}
counter_bits = {BITS["motor"]}

[columns.motor_angle_cmd_rad]
source = 'MOT_REF'

[columns.drive_torque_Nm]
source = 'TQ_DRIVE'
'''


def rig_text(*, inertias: bool = True, ratio_map: bool = True) -> str:
    """The partial rig file: only what identification needs, in the keys of the rig files."""
    parts = []
    if inertias:
        parts.append(f"[drive_train]\nflywheel_inertia_kg_m2 = {J_F!r}\nload_inertia_kg_m2 = {J_L!r}\n")
    if ratio_map:
        parts.append(f"[ratio_map]\nplanetary_constant = {X_PLANETARY!r}\nfixed_ratio = {R_FIXED!r}\n")
    parts.append(f"[motor_to_sphere]\nreduction = {REDUCTION!r}\nsphere_angle_at_motor_zero_rad = {PHI0!r}\n")
    return "\n".join(parts)


def spin_down():
    """Two drill spin-ups at ratio 0, each followed by a free coast to rest."""
    t = np.arange(0.0, 8.0, DT_S)
    ref = np.zeros_like(t)

    def drive(tk, w):
        return 2.0 if (tk < 0.45 or 4.0 <= tk < 4.3) else 0.0

    return t, ref, simulate(t, ref, drive)


def staircase(hold_s: float = 1.5):
    """Steps of the nominal motor reference over ratios −2…2 and back, with the flywheel held at 30 rad/s."""
    levels = list(np.arange(-2.0, 2.001, 0.25)) + list(np.arange(1.75, -2.001, -0.25)) + list(np.arange(-1.75, 1.001, 0.25))
    spin = 2.0
    t = np.arange(0.0, spin + hold_s * len(levels), DT_S)
    k = np.clip(((t - spin) // hold_s).astype(int), 0, len(levels) - 1)
    r_des = np.where(t < spin, 0.0, np.asarray(levels)[k])
    ref = motor_ref_for_ratio(r_des)
    sim = simulate(t, ref, speed_target=30.0)
    steps = [(spin + i * hold_s, spin + (i + 1) * hold_s) for i in range(len(levels))]
    return t, ref, sim, steps


def cpa_like():
    """Report table 5.1 in this model: ratio init (up to r = 1 and back to the nominal 0), zero
    ratio, drill on 4–10 s at the nominal zero ratio, then drill off and a slow ratio motion."""
    t = np.arange(0.0, 16.0, DT_S)
    r_des = np.where(t < 1.0, t, np.where(t < 2.0, 2.0 - t, 0.0))
    r_des = np.where(t >= 10.0, 0.5 * np.sin(0.5 * (t - 10.0)), r_des)
    ref = motor_ref_for_ratio(r_des)

    def drive(tk, w):
        return 0.5 if 4.0 <= tk < 10.0 else 0.0

    return t, ref, simulate(t, ref, drive)
