"""The simulator as a target: physics and target-side control, one compiled call per block.

:class:`SimTarget` implements :class:`~acquisition.target.executor.TargetExecutor` around the
digital twin (:class:`acquisition.sim.SimRig`'s physics, initial state and seeded read noise). Each
:meth:`SimTarget.run_block` runs :func:`acquisition.target.kernel.run_sim_kernel`: for every period
the control step on the period's counters, then the physics sub-steps under the torques it
commanded, then the next observation. When the documents carry a plugged-in object that is not
one of the hysteresis package's compensators or a Coulomb-viscous feed-forward (a test's own
model, say), the same periods run through the plain-Python reference step
(:class:`acquisition.target.reference.ReferenceControl`) instead, with the same physics.

:func:`pack_constants` turns the documents into the kernel's constant arrays and
:func:`run_recorded_compiled` runs the compiled step over recorded counters (the counterpart of
:func:`acquisition.target.reference.run_recorded`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dhcvt.acquisition.control import EncoderChannel, RatioController
from dhcvt.acquisition.control.encoders import EncoderTriple
from dhcvt.acquisition.control.ratio_controller import CoulombViscousFeedForward
from dhcvt.acquisition.control.ratio_feedback import RatioFeedback
from dhcvt.acquisition.control.servo import ServoPDParams, tustin_lead_lag
from dhcvt.acquisition.errors import RigError
from dhcvt.acquisition.rig import EncoderSpec, RigCommand
from dhcvt.acquisition.target import kernel as K
from dhcvt.acquisition.target.blocks import (
    SAMPLE_DTYPE,
    STATUS_HOLD_FILL,
    TRUTH_FIELDS,
    BlockError,
    check_setpoint_block,
    sample_block,
    setpoint_block,
)
from dhcvt.acquisition.target.documents import (
    friction_feedforwards,
    ratio_feedback_from_doc,
    ratio_params_from_doc,
)
from dhcvt.acquisition.target.executor import TargetDocuments
from dhcvt.acquisition.target.reference import (
    MEASURED_RATIO_MIN_FLYWHEEL_SPEED_RAD_PER_S,
    ReferenceControl,
    compensator_from_documents,
    fault_text,
)
from dhcvt.hysteresis.inverse import _ANALYTIC_PI, _BRACKETING
from dhcvt.ident.kinematics import MotorToSphere, RatioMap

_SPI = ("period", "control_mode", "drive_mode", "flags", "phase_index")
_SPF = ("motor_angle_ref_rad", "ratio_ref", "ref_blend", "load_angle_ref_rad", "load_accel_ref_rad_per_s2",
        "drive_torque_Nm", "flywheel_speed_ref_rad_per_s")


def documents_only(documents: TargetDocuments, compensator: Any) -> bool:
    """Whether the compensator and friction objects are the project's own document types
    (not objects plugged in by a caller), i.e. what a C target can be generated from."""
    from dhcvt.hysteresis.inverse import Compensator

    if compensator is not None and not isinstance(compensator, Compensator):
        return False
    for name in ("input_friction", "output_friction"):
        obj = documents.objects.get(name)
        if obj is not None and type(obj) is not CoulombViscousFeedForward:
            return False
    return True


def compilable(documents: TargetDocuments, compensator: Any) -> bool:
    """Whether the compiled step can run these documents (else: the reference step).

    The compiled step runs the classical PI's analytic inverse and the bracketing inverse of
    models built from plain plays (modified PI, Krasnosel'skii-Pokrovskii Preisach). A
    generalized PI (envelope functions) runs in the reference step.
    """
    from dhcvt.hysteresis.inverse import Compensator

    if compensator is not None and not isinstance(compensator, Compensator):
        return False
    if compensator is not None and (compensator._mode not in (_ANALYTIC_PI, _BRACKETING) or compensator._E.size):
        return False
    for name in ("input_friction", "output_friction"):
        obj = documents.objects.get(name)
        if obj is not None and type(obj) is not CoulombViscousFeedForward:
            return False
    bits = [int(e["counter_bits"]) for e in documents.control["encoders"].values()]
    return max(bits) <= 62


def pack_constants(documents: TargetDocuments, compensator: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ki, kf, comp_P) of the kernel for the documents (layouts: acquisition.target.kernel)."""
    c = documents.control
    dt = float(c["period_s"])
    ki = np.zeros(K.N_KI, dtype=np.int64)
    kf = np.zeros(K.N_KF)
    specs = {name: EncoderSpec(int(e["counts_per_rev"]), int(e["counter_bits"])) for name, e in c["encoders"].items()}
    triple = EncoderTriple(*(EncoderChannel(specs[n], dt) for n in ("flywheel", "load", "motor")))
    for j, (mod, half, rpc, edt, h2, k0, k1, k2) in enumerate(triple._consts):
        ki[2 * j], ki[2 * j + 1] = mod, half
        kf[6 * j: 6 * j + 6] = (rpc, edt, h2, k0, k1, k2)
    ratio_map = RatioMap(c["ratio_map"]["planetary_constant"], c["ratio_map"]["fixed_ratio"])
    m2s = MotorToSphere(c["motor_to_sphere"]["reduction"], c["motor_to_sphere"]["sphere_angle_at_motor_zero_rad"])
    for offset, key in ((K.KF_RC, "ratio_controller"), (K.KF_RCM, "ratio_controller_motion")):
        params = ratio_params_from_doc(c[key])
        ctl = RatioController(params, ratio_map, m2s, dt)
        kf[offset: offset + 14] = [float(v) for v in ctl._consts]
        kf[offset + K.RC_COULOMB] = params.coulomb_torque_Nm
        kf[offset + K.RC_VISCOUS] = params.viscous_Nm_s_per_rad
        kf[offset + K.RC_VS] = params.friction_smoothing_velocity_rad_per_s
        kf[offset + K.RC_RMIN] = params.ratio_min
        kf[offset + K.RC_RMAX] = params.ratio_max
    kf[K.KF_X] = ratio_map.planetary_constant
    kf[K.KF_RFR2] = ratio_map.fixed_ratio ** 2
    kf[K.KF_PHI0] = m2s.sphere_angle_at_motor_zero_rad
    kf[K.KF_N] = m2s.reduction
    g = c.get("gravity")
    if g is not None:
        ki[K.KI_HAS_GRAVITY] = 1
        kf[K.KF_G_MGL], kf[K.KF_G_KL] = g["m_g_L_Nm"], g["k_L2_Nm_per_rad"]
        kf[K.KF_G_PHI], kf[K.KF_G_N] = g["neutral_sphere_angle_rad"], g["reduction"]
    s = c.get("servo")
    if s is not None:
        ki[K.KI_HAS_SERVO] = 1
        sp = ServoPDParams(s["proportional_gain_Nm_per_rad"], s["zero_time_constant_s"], s["pole_time_constant_s"])
        kf[K.KF_S_B0], kf[K.KF_S_B1], kf[K.KF_S_A1] = tustin_lead_lag(sp, dt)
        kf[K.KF_S_KP] = sp.proportional_gain_Nm_per_rad
        kf[K.KF_S_INT_ON] = 0.0 if s["integral_time_s"] is None else 1.0
        kf[K.KF_S_TI] = 1.0 if s["integral_time_s"] is None else s["integral_time_s"]
        kf[K.KF_S_ACC_ON] = 1.0 if s["acceleration_feedforward"] else 0.0
        kf[K.KF_S_INERTIA] = s["inertia_kg_m2"]
        kf[K.KF_S_LIMIT] = s["torque_limit_Nm"]
    a = c["torque_abstraction"]
    kf[K.KF_A_IF], kf[K.KF_A_IL] = a["flywheel_inertia_kg_m2"], a["load_inertia_kg_m2"]
    kf[K.KF_A_RMIN], kf[K.KF_A_RMAX] = a["ratio_min"], a["ratio_max"]
    kf[K.KF_A_MAXRATE], kf[K.KF_A_MINSPEED] = a["max_ratio_rate_per_s"], a["min_flywheel_speed_rad_per_s"]
    kf[K.KF_DT] = dt
    d = c["drive"]
    kf[K.KF_D_GAIN], kf[K.KF_D_TI] = d["gain_Nm_s_per_rad"], d["integral_time_s"]
    kf[K.KF_D_LIMIT], kf[K.KF_D_BAND] = d["torque_limit_Nm"], d["integration_band_fraction"]
    kf[K.KF_DRIVE_LIMIT] = c["drive_torque_limit_Nm"]
    ff = c["friction_feedforward"]
    fraction = float(ff["input_fraction"])
    inp, out = friction_feedforwards(documents, fraction)
    if inp is not None:
        ki[K.KI_HAS_IN_FF] = 1
        kf[K.KF_IN_C], kf[K.KF_IN_V] = inp.coulomb_torque_Nm, inp.viscous_Nm_s_per_rad
        kf[K.KF_IN_VS], kf[K.KF_IN_FRAC] = inp.smoothing_velocity_rad_per_s, inp.fraction
    if out is not None:
        ki[K.KI_HAS_OUT_FF] = 1
        kf[K.KF_OUT_C], kf[K.KF_OUT_V] = out.coulomb_torque_Nm, out.viscous_Nm_s_per_rad
        kf[K.KF_OUT_VS], kf[K.KF_OUT_FRAC] = out.smoothing_velocity_rad_per_s, out.fraction
    kf[K.KF_FF_MINSPEED] = ff["min_flywheel_speed_rad_per_s"]
    il = c["interlocks"]
    kf[K.KF_SPH_MIN], kf[K.KF_SPH_MAX] = il["sphere_angle_min_rad"], il["sphere_angle_max_rad"]
    kf[K.KF_MAX_SPEED], kf[K.KF_SAFE_TORQUE] = il["max_flywheel_speed_rad_per_s"], il["safe_motor_torque_limit_Nm"]
    kf[K.KF_MEAS_MIN] = MEASURED_RATIO_MIN_FLYWHEEL_SPEED_RAD_PER_S
    fb = ratio_feedback_from_doc(c.get("ratio_feedback"))
    if fb is not None:
        ki[K.KI_HAS_FB] = 1
        kf[K.KF_FB_KI], kf[K.KF_FB_KP] = fb.integral_gain_per_s, fb.proportional_gain
        kf[K.KF_FB_LIMIT], kf[K.KF_FB_MINSPEED] = fb.correction_limit_rad, fb.min_flywheel_speed_rad_per_s
        kf[K.KF_FB_ALPHA] = RatioFeedback(fb, dt)._alpha
    comp_P = np.zeros((1, 1))
    if compensator is not None:
        analytic = compensator._mode == _ANALYTIC_PI
        ki[K.KI_COMP_KIND] = 1 if analytic else 2
        comp_P = compensator._P
        kf[K.KF_C_OFFSET], kf[K.KF_C_LO], kf[K.KF_C_HI] = compensator._offset, compensator._lo, compensator._hi
        if not analytic:
            kf[K.KF_C_TOL], kf[K.KF_C_SLOPE] = compensator._tol, compensator._slope_ref
    return ki, kf, comp_P


def first_motor_angle_rad(documents: TargetDocuments, raw_motor_counts: int) -> float:
    """The motor angle of the first reading (counter as two's complement; acquisition.control.encoders)."""
    e = documents.control["encoders"]["motor"]
    mod = 1 << int(e["counter_bits"])
    raw = int(raw_motor_counts)
    offset = -mod if raw >= mod // 2 else 0
    return (raw + offset) * (2.0 * math.pi / int(e["counts_per_rev"]))


def _reset_compensator(comp: Any, theta_m0: float) -> None:
    if comp is not None:
        comp.reset(float(theta_m0))


def _setpoint_arrays(block: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    sp_i = np.empty((block.shape[0], 5), dtype=np.int64)
    sp_f = np.empty((block.shape[0], 7))
    for j, name in enumerate(_SPI):
        sp_i[:, j] = block[name]
    for j, name in enumerate(_SPF):
        sp_f[:, j] = block[name]
    return sp_i, sp_f


def run_recorded_compiled(documents: TargetDocuments, setpoints: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The compiled step over recorded set-points and raw counters (n, 3): a sample block."""
    comp = compensator_from_documents(documents)
    if not compilable(documents, comp):
        raise BlockError("run_recorded_compiled: the documents hold objects the compiled step cannot run")
    ki, kf, comp_P = pack_constants(documents, comp)
    counts = np.ascontiguousarray(counts, dtype=np.int64)
    if comp is not None:
        _reset_compensator(comp, first_motor_angle_rad(documents, counts[0, 2]))
    z = comp._z if comp is not None else np.zeros(1)
    flag = comp._flag if comp is not None else np.zeros(2)
    ci = np.zeros(K.N_CI, dtype=np.int64)
    ci[K.CI_PREV_MODE] = -1
    cf = np.zeros(K.N_CF)
    sp_i, sp_f = _setpoint_arrays(setpoints)
    out = sample_block(setpoints.shape[0])
    K.run_recorded_kernel(ci, cf, ki, kf, comp_P, z, flag, sp_i, sp_f, counts, out)
    return out


class SimTarget:
    """The digital twin with its target-side control (module docstring).

    Parameters
    ----------
    params : RigParams
    seed, encoder_noise, initial_ratio, initial_flywheel_velocity_rad_per_s
        As for :class:`acquisition.sim.SimRig` (same initial state, same read-noise stream).
    force_reference : bool
        Run the plain-Python reference step even when the compiled one could (tests).
    """

    backend = "sim"

    def __init__(self, params: Any, *, seed: int = 0, encoder_noise: bool = True, initial_ratio: float = 0.0,
                 initial_flywheel_velocity_rad_per_s: float = 0.0, force_reference: bool = False) -> None:
        from dhcvt.acquisition.sim import SimRig

        if isinstance(params, SimRig):  # run on an existing rig, from where it is
            self.rig = params
        else:
            self.rig = SimRig(params, seed=seed, encoder_noise=encoder_noise, initial_ratio=initial_ratio,
                              initial_flywheel_velocity_rad_per_s=initial_flywheel_velocity_rad_per_s)
        self.params = self.rig.parameters
        #: Periods the rig had run before :meth:`configure` (t_s = (period_origin + period)·dt).
        self.period_origin = 0
        self.force_reference = bool(force_reference)
        self._documents: TargetDocuments | None = None
        self._fault: str | None = "not configured"
        self._next = 0
        self._last_setpoint = setpoint_block(0, 1)[0]

    # --- TargetExecutor -------------------------------------------------------------------------
    @property
    def period_s(self) -> float:
        return float(self.params.control_period_s)

    @property
    def next_period(self) -> int:
        return self._next

    @property
    def fault(self) -> str | None:
        return self._fault

    @property
    def truth_channels(self) -> tuple[str, ...]:
        """The ``truth_*`` fields this target fills (the simulator's truth; names without the prefix)."""
        return TRUTH_FIELDS

    @property
    def compiled(self) -> bool:
        """Whether the compiled step runs the control (False: the Python reference step)."""
        return self._reference is None

    def configure(self, documents: TargetDocuments) -> None:
        if not isinstance(documents, TargetDocuments):
            raise BlockError(f"SimTarget.configure: expected TargetDocuments, got {type(documents).__name__}")
        if abs(float(documents.control["period_s"]) - self.period_s) > 1e-12:
            raise BlockError(
                f"control document: period_s {documents.control['period_s']!r} differs from the target's "
                f"{self.period_s!r} s"
            )
        self._fault = "not configured"
        comp = compensator_from_documents(documents)
        self._reference: ReferenceControl | None = None
        if self.force_reference or not compilable(documents, comp):
            self._reference = ReferenceControl(documents)
        else:
            self._ki, self._kf, self._comp_P = pack_constants(documents, comp)
            self._comp = comp
            self._ci = np.zeros(K.N_CI, dtype=np.int64)
            self._ci[K.CI_PREV_MODE] = -1
            self._cf = np.zeros(K.N_CF)
            sample = self.rig.read()
            self._obs = np.array([sample.flywheel_counts, sample.load_counts, sample.motor_counts]
                                 + [sample.truth[k] for k in _TRUTH_KEYS], dtype=float)
            if comp is not None:
                _reset_compensator(comp, first_motor_angle_rad(documents, sample.motor_counts))
            self._z = comp._z if comp is not None else np.zeros(1)
            self._flag = comp._flag if comp is not None else np.zeros(2)
        self._documents = documents
        self._next = 0
        self.period_origin = int(self.rig._k)
        self._fault = None

    def _noise_rows(self, n: int) -> np.ndarray:
        """The read noise of the next ``n`` observations, drawn as SimRig draws it."""
        rig = self.rig
        if not rig._noisy:
            return np.zeros((n, 3))
        out = np.empty((n, 3))
        i = 0
        while i < n:
            if rig._noise_pos >= rig._noise_block.shape[0]:
                rig._noise_block = rig._params.encoder_noise_std_counts * rig._rng.standard_normal((1024, 3))
                rig._noise_pos = 0
            take = min(n - i, rig._noise_block.shape[0] - rig._noise_pos)
            out[i: i + take] = rig._noise_block[rig._noise_pos: rig._noise_pos + take]
            rig._noise_pos += take
            i += take
        return out

    def run_block(self, setpoints: np.ndarray) -> np.ndarray:
        if self._documents is None:
            raise BlockError("SimTarget.run_block: not configured (call configure(documents) first)")
        if self._fault is not None:
            raise BlockError(f"SimTarget.run_block: the target is in its safe state ({self._fault}); block refused")
        block = check_setpoint_block(setpoints, self._next)
        n = block.shape[0]
        if n == 0:
            return np.empty(0, dtype=SAMPLE_DTYPE)
        if self._reference is not None:
            out = self._run_reference(block)
        else:
            out = self._run_compiled(block, stop_on_fault=True)
        self._last_setpoint = block[out.shape[0] - 1] if out.shape[0] else self._last_setpoint
        return out

    def run_hold(self, n_periods: int) -> np.ndarray:
        if self._documents is None:
            raise BlockError("SimTarget.run_hold: not configured")
        block = setpoint_block(self._next, int(n_periods))  # MODE_HOLD, drive off
        if self._reference is not None:
            out = self._run_reference(block)
        else:
            out = self._run_compiled(block, stop_on_fault=False)
        out["status"] |= STATUS_HOLD_FILL
        return out

    def enter_safe_state(self, reason: str) -> None:
        try:
            if self._fault is None:
                self._fault = str(reason)
            if self._reference is not None:
                self._reference.enter_safe_state(str(reason))
            elif self._documents is not None:
                if self._ci[K.CI_SAFE] == 0:
                    self._ci[K.CI_SAFE] = 1
                    self._ci[K.CI_FAULT] = K.FAULT_EXTERNAL
                    self._cf[K.CF_HOLD] = self._cf[K.CF_MOTOR_ANGLE]
            self.rig.enter_safe_state()
        except BaseException:  # noqa: BLE001 - must not raise
            pass

    # --- internals ------------------------------------------------------------------------------
    def _run_compiled(self, block: np.ndarray, *, stop_on_fault: bool) -> np.ndarray:
        rig = self.rig
        n = block.shape[0]
        sp_i, sp_f = _setpoint_arrays(block)
        out = np.empty(n, dtype=SAMPLE_DTYPE)
        noise = self._noise_rows(n)
        done = K.run_sim_kernel(self._ci, self._cf, self._ki, self._kf, self._comp_P, self._z, self._flag, sp_i, sp_f,
                                out, rig._s, rig._p, rig._n_sub, rig._h, rig._q, noise, self._obs, stop_on_fault)
        if done < 0:
            k = -done
            rig._k += k
            self._next += k
            self._fault = f"simulator state became non-finite at t = {rig.t_s:.4f} s (numerical blow-up)"
            raise RigError(f"SimTarget: {self._fault}")
        rig._k += done
        self._next += done
        obs = self._obs
        rig._sample = rig._sample_of((obs[0], obs[1], obs[2]), tuple(obs[3:].tolist()))
        if self._ci[K.CI_SAFE] != 0 and self._fault is None:
            assert self._documents is not None  # the compiled path runs configured
            self._fault = fault_text(int(self._ci[K.CI_FAULT]), float(self._cf[K.CF_FAULT_VALUE]),
                                     float(self._cf[K.CF_HOLD]), self._documents.control, self._next - 1)
        return out[:done] if done < n else out

    def _run_reference(self, block: np.ndarray) -> np.ndarray:
        rig, ctl = self.rig, self._reference
        assert ctl is not None  # the reference path runs configured
        n = block.shape[0]
        out = np.empty(n, dtype=SAMPLE_DTYPE)
        done = 0
        for k in range(n):
            sample = rig.read()
            was_safe = ctl.safe
            row = ctl.step(block[k], sample.flywheel_counts, sample.load_counts, sample.motor_counts)
            values = row + tuple(sample.truth[key] for key in _TRUTH_KEYS)
            out[k] = values
            rig.write(RigCommand(float(row[8]), float(row[9])))
            rig.advance()
            self._next += 1
            done = k + 1
            if not was_safe and ctl.safe:
                if self._fault is None:
                    self._fault = ctl.fault
                break
        return out[:done]

    def describe(self) -> dict[str, Any]:
        d = self.rig.describe()
        d["target"] = "SimTarget (compiled control)" if self._documents is not None and self._reference is None else "SimTarget"
        return d

    def close(self) -> None:
        self.rig.close()


from dhcvt.acquisition.sim.simrig import TRUTH_KEYS as _TRUTH_KEYS  # noqa: E402
