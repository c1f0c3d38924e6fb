"""Figures of merit of validation runs, from what a real rig records (never ``truth_`` columns).

CPA run (report table 5.1; plan ``cpa``; ``phase_index`` 0 init, 1 zero ratio, 2 zero ratio with
the flywheel spun up, 3 motion):

* zero-ratio phase: load displacement and *effective ratio* Δθ_load/Δθ_flywheel over the spin-up
  phase (report eq. 5.2 as increments: 12/40 = 0.3 on the as-built rig);
* motion phase: load tracking error e = θ_ref − θ_load (encoder), its RMS and max over the
  *controllable* part: from the motion start until |e| first exceeds ``error_limit_rad`` or the
  flywheel falls below :data:`ident.ratio.MIN_FLYWHEEL_SPEED_RAD_PER_S` (then the torque
  abstraction, eq. 4.2, can no longer act);
* energy: flywheel kinetic energy ½·I_f·ω_f² at the motion start (I_f from the rig parameters in
  the dataset), work of the drive (input motor) over the motion, ∫ τ_drive·ω_f dt.

Staircase run (report exp. 3, fig. 5.12; plan ``staircase``): one static point per settled level
(:func:`ident.ratio.staircase_steady_states`); ratio error = measured − desired, its RMS and max,
and the loop width: at each desired level reached from both sides, |r_up − r_down|; the
overshoot at each step: how far the experimental ratio r = Δθ_load/Δθ_flywheel (encoder
increments over a centred ``overshoot_window_s``, :func:`ident.ratio.experimental_ratio`) goes past
the new level in the direction of the step, over the step's transition and hold,
max(0, max_t s·(r(t) − r_level)) with s = sign(r_level − r_previous level).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dhcvt.ident.encoder import counts_to_angle_rad
from dhcvt.ident.errors import DatasetError
from dhcvt.ident.ratio import MIN_FLYWHEEL_SPEED_RAD_PER_S, staircase_steady_states

__all__ = ["CPA_PHASES", "cpa_metrics", "encoder_angle_from_start_rad", "staircase_metrics", "staircase_overshoot"]

#: phase_index values of the CPA plan.
CPA_PHASES = {"init": 0, "zero": 1, "spin_up": 2, "motion": 3}


def encoder_angle_from_start_rad(ds: Any, name: str) -> np.ndarray:
    """Unwrapped angle of encoder ``name`` in rad, measured from the dataset's first sample."""
    col = f"{name}_counts"
    if col not in ds.data.columns:
        raise DatasetError(f"{ds.path}: column {col!r} missing; expected the {name} encoder counter")
    angle = counts_to_angle_rad(ds.data[col].to_numpy(), ds.counts_per_rev(name), ds.counter_bits(name))
    # Counters start anywhere (as a real rig's do); the plans measure from their first sample.
    return angle - angle[0]


def _column(ds: Any, name: str) -> np.ndarray:
    if name not in ds.data.columns:
        raise DatasetError(f"{ds.path}: column {name!r} missing; expected it in a {ds.experiment} dataset")
    return ds.data[name].to_numpy(dtype=float)


def _flywheel_inertia_kg_m2(ds: Any) -> float | None:
    params = ds.rig_parameters or {}
    value = (params.get("drive_train") or {}).get("flywheel_inertia_kg_m2")
    return float(value) if isinstance(value, (int, float)) else None


def cpa_metrics(ds: Any, *, error_limit_rad: float = 0.02) -> dict[str, Any]:
    """Figures of merit of one CPA dataset (see the module docstring).

    Parameters
    ----------
    ds : ident.dataset.Dataset
        A ``cpa`` dataset (columns ``t_s``, the counters, ``phase_index``,
        ``load_angle_ref_rad``, ``drive_torque_Nm``, ``flywheel_velocity_est_rad_per_s``), or a
        log of a CPA run without the plan's markers: the phases are then found from the signals
        (:func:`dhcvt.ident.segments.cpa_phases`, needs ``drive_torque_Nm``), the flywheel speed
        is the offline Kalman/RTS estimate, and what a missing column prevents (tracking without
        ``load_angle_ref_rad``) is NaN and named under ``not_measured``.
    error_limit_rad : float
        Tracking error beyond which the motion no longer counts as controlled, rad.

    Returns
    -------
    dict
        ``zero_phase_effective_ratio``, ``zero_phase_load_travel_rad``,
        ``flywheel_speed_at_motion_start_rad_per_s``, ``controllable_motion_s``,
        ``flywheel_run_down_s`` (motion start until the flywheel is below the ratio threshold,
        or the whole motion phase),
        ``motion_phase_s``, ``tracking_rms_rad``, ``tracking_max_rad``,
        ``flywheel_energy_at_motion_start_J``, ``drive_work_motion_J``,
        ``motion_end_cause`` (``'tracking-error'``, ``'flywheel-stopped'`` or ``'run-end'``),
        ``phases`` (start, end, found by) and, when something could not be measured,
        ``not_measured`` (metric → why).
    """
    from dhcvt.ident.segments import cpa_phases

    ds = ds.without_truth()
    data = ds.data
    t = _column(ds, "t_s")
    th_f = encoder_angle_from_start_rad(ds, "flywheel")
    th_l = encoder_angle_from_start_rad(ds, "load")
    phases = cpa_phases(ds)
    not_measured: dict[str, str] = {}
    if "drive_torque_Nm" in data.columns:
        drive = _column(ds, "drive_torque_Nm")
    else:
        drive = None
        not_measured["drive_work_motion_J"] = "column 'drive_torque_Nm' missing"
    if "flywheel_velocity_est_rad_per_s" in data.columns:
        w_f = _column(ds, "flywheel_velocity_est_rad_per_s")
    else:  # a log without the plan's online estimate: the offline Kalman/RTS estimate
        from dhcvt.ident.velocity import smooth_velocity

        w_f = smooth_velocity(t, th_f, ds.counts_per_rev("flywheel"))[1]
    spin_seg, zero_seg, motion_seg = (phases.get(k) for k in ("cpa-spin-up", "cpa-zero", "cpa-motion"))
    spin = np.arange(spin_seg.start, spin_seg.stop) if spin_seg else np.zeros(0, int)
    zero = np.arange(zero_seg.start, zero_seg.stop) if zero_seg else np.zeros(0, int)
    motion = np.arange(motion_seg.start, motion_seg.stop) if motion_seg else np.zeros(0, int)
    if spin.size < 2 or motion.size < 2:
        raise DatasetError(
            f"{ds.path}: CPA phases incomplete (spin-up {spin.size} samples, motion {motion.size}); "
            "expected a CPA run that reached its motion phase"
        )
    d_f = th_f[spin[-1]] - th_f[spin[0]]
    eff = float((th_l[spin[-1]] - th_l[spin[0]]) / d_f) if abs(d_f) > 1e-9 else float("nan")
    i0 = int(motion[0])
    too_slow = np.nonzero(np.abs(w_f[motion]) < MIN_FLYWHEEL_SPEED_RAD_PER_S)[0]
    n_slow = int(too_slow[0]) if too_slow.size else motion.size
    if "load_angle_ref_rad" in data.columns:
        ref = _column(ds, "load_angle_ref_rad")
        err = ref[motion] - th_l[motion]
        too_far = np.nonzero(np.abs(err) > error_limit_rad)[0]
        n_err = int(too_far[0]) if too_far.size else motion.size
    else:
        err = None
        n_err = motion.size
        for key in ("controllable_motion_s", "tracking_rms_rad", "tracking_max_rad"):
            not_measured[key] = "column 'load_angle_ref_rad' missing (the load position reference)"
    n_ok = min(n_err, n_slow)
    run_down_s = float(t[motion[n_slow]] - t[i0]) if n_slow < motion.size else float(t[motion[-1]] - t[i0])
    if err is None:
        cause = "run-end" if n_slow == motion.size else "flywheel-stopped"
    else:
        cause = "run-end" if n_ok == motion.size else ("tracking-error" if n_err <= n_slow else "flywheel-stopped")
    ok = err[:n_ok] if err is not None else np.zeros(0)
    dt = np.diff(t[motion], append=t[motion][-1])
    inertia = _flywheel_inertia_kg_m2(ds)
    if inertia is None:
        not_measured["flywheel_energy_at_motion_start_J"] = "rig key 'drive_train.flywheel_inertia_kg_m2' missing"
    out = {
        "zero_phase_effective_ratio": eff,
        "zero_phase_load_travel_rad": float(th_l[zero[-1]] - th_l[zero[0]]),
        "flywheel_speed_at_motion_start_rad_per_s": float(w_f[i0]),
        "controllable_motion_s": (float(t[motion[n_ok - 1]] - t[i0]) if n_ok else 0.0) if err is not None else float("nan"),
        "motion_phase_s": float(t[motion[-1]] - t[i0]),
        "motion_end_cause": cause,
        "flywheel_run_down_s": run_down_s,
        "tracking_rms_rad": float(np.sqrt(np.mean(ok**2))) if ok.size else float("nan"),
        "tracking_max_rad": float(np.max(np.abs(ok))) if ok.size else float("nan"),
        "error_limit_rad": float(error_limit_rad),
        "flywheel_energy_at_motion_start_J": (0.5 * inertia * float(w_f[i0]) ** 2) if inertia else float("nan"),
        "drive_work_motion_J": float(np.sum(drive[motion] * w_f[motion] * dt)) if drive is not None else float("nan"),
        "phases": {k: [v.t_start_s, v.t_end_s, v.found_by] for k, v in phases.items()},
    }
    if not_measured:
        out["not_measured"] = not_measured
    return out


def staircase_overshoot(ds: Any, *, window_s: float = 0.1) -> list[dict[str, float]]:
    """Overshoot of the measured ratio at every step of a staircase dataset (module docstring).

    Parameters
    ----------
    ds : ident.dataset.Dataset
        A ``staircase`` dataset with the plan's markers ``phase_index`` (1 transition, 2 hold),
        ``level_index`` and ``ratio_desired``, and the flywheel and load counters.
    window_s : float
        Window of the experimental ratio, s (0.1 s at 20 rad/s: ≈640 flywheel counts, so the
        quantisation of the ratio is ≈1e-3, well below the overshoot bound it is checked against).

    Returns
    -------
    list of dict
        One per step (the first level, reached by the initialisation, has none): ``level``,
        ``ratio_from``, ``ratio_to``, ``overshoot`` (≥ 0, dimensionless ratio).
    """
    from dhcvt.ident.ratio import experimental_ratio

    ds = ds.without_truth()
    for name in ("phase_index", "level_index", "ratio_desired"):
        _column(ds, name)
    t = _column(ds, "t_s")
    r = experimental_ratio(t, encoder_angle_from_start_rad(ds, "flywheel"), encoder_angle_from_start_rad(ds, "load"),
                           window_s=window_s)
    phase = _column(ds, "phase_index")
    level = _column(ds, "level_index")
    desired = _column(ds, "ratio_desired")
    hold_value: dict[int, float] = {}
    for k in np.unique(level[phase == 2]).astype(int):
        sel = (phase == 2) & (level == k)
        hold_value[int(k)] = float(np.median(desired[sel]))
    out = []
    for k in sorted(hold_value):
        if k - 1 not in hold_value:
            continue
        target, previous = hold_value[k], hold_value[k - 1]
        sign = float(np.sign(target - previous))
        if sign == 0.0:
            continue
        sel = ((phase == 1) | (phase == 2)) & (level == k) & np.isfinite(r)
        past = sign * (r[sel] - target)
        out.append({"level": int(k), "ratio_from": previous, "ratio_to": target,
                    "overshoot": float(max(0.0, np.max(past))) if past.size else float("nan")})
    return out


def staircase_metrics(ds: Any, **steady_options: Any) -> dict[str, Any]:
    """Ratio error and loop width of one staircase dataset (see the module docstring).

    Returns
    -------
    dict
        ``ratio_error_rms``, ``ratio_error_max``, ``loop_width_max``, ``loop_width_at_zero``
        (at the desired level nearest 0 reached from both sides), ``n_levels`` and ``levels``
        (list of per-level dicts: desired, measured, direction); with the plan's markers also
        ``overshoot_max`` (the largest :func:`staircase_overshoot` of its steps) and
        ``overshoots`` (per step).
    """
    steady = staircase_steady_states(ds.without_truth(), **steady_options)
    if len(steady) == 0:
        raise DatasetError(f"{ds.path}: no settled staircase level found")
    desired = steady["ratio_desired"].to_numpy(dtype=float)
    measured = steady["ratio_measured"].to_numpy(dtype=float)
    direction = steady["direction"].to_numpy(dtype=int)
    err = measured - desired
    widths: dict[float, float] = {}
    for level in np.unique(np.round(desired, 6)):
        at = np.isclose(desired, level, atol=1e-6)
        up = measured[at & (direction > 0)]
        down = measured[at & (direction < 0)]
        if up.size and down.size:
            widths[float(level)] = float(abs(up.mean() - down.mean()))
    at_zero = float("nan")
    if widths:
        nearest = min(widths, key=abs)
        at_zero = widths[nearest]
    out: dict[str, Any] = {}
    if all(c in ds.data.columns for c in ("phase_index", "level_index", "ratio_desired")):
        steps = staircase_overshoot(ds)
        values = [s["overshoot"] for s in steps if s["overshoot"] == s["overshoot"]]
        out["overshoot_max"] = max(values) if values else float("nan")
        out["overshoots"] = steps
    return out | {
        "ratio_error_rms": float(np.sqrt(np.mean(err**2))),
        "ratio_error_max": float(np.max(np.abs(err))),
        "loop_width_max": max(widths.values()) if widths else float("nan"),
        "loop_width_at_zero": at_zero,
        "n_levels": int(len(steady)),
        "levels": [
            {"ratio_desired": float(d), "ratio_measured": float(m), "direction": int(s)}
            for d, m, s in zip(desired, measured, direction, strict=True)
        ],
    }
