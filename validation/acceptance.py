"""Acceptance of a validation: the checks on its figures of merit and the result record.

The checks are the inequalities the failed experiment's remedy must meet (report §5.3–5.4,
§6.2), each evaluated on the validation's own numbers (:func:`acceptance_checks`); the figures
of merit come from :mod:`ident.validation_metrics` (encoder data only) and, on the simulator,
the energy balance of the friction (:func:`friction_energy_check`). Used by
:func:`dhcvt.validation.evaluate.evaluate_datasets`, which :func:`dhcvt.validation.runs.run_validation`
ends with.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from dhcvt.acquisition.errors import InvalidParameterError

__all__ = [
    "ENERGY_TRUTH_CHANNELS",
    "AcceptanceCheck",
    "ValidationResult",
    "acceptance_checks",
    "friction_energy_check",
]


@dataclass(frozen=True)
class AcceptanceCheck:
    """One acceptance inequality, evaluated on this validation's own numbers."""

    name: str
    value: float
    threshold: str
    passed: bool

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "value": self.value, "threshold": self.threshold, "passed": self.passed}


@dataclass(frozen=True)
class ValidationResult:
    """Metrics per run, acceptance checks and where everything was written."""

    out_dir: str
    metrics: Mapping[str, Mapping[str, Any]]
    checks: tuple[AcceptanceCheck, ...]
    datasets: Mapping[str, str]
    statuses: Mapping[str, str]
    figures: tuple[str, ...] = field(default=())
    report: str | None = None
    rig: Mapping[str, Any] | None = None

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    def to_dict(self) -> dict[str, Any]:
        return {
            "runs": {k: dict(v) for k, v in self.metrics.items()},
            "checks": [c.to_dict() for c in self.checks],
            "all_checks_passed": self.passed,
            "datasets": dict(self.datasets),
            "statuses": dict(self.statuses),
            "figures": list(self.figures),
            "report": self.report,
            "rig": None if self.rig is None else dict(self.rig),
        }


def _check(name: str, value: float, ok: Callable[[float], bool], threshold: str) -> AcceptanceCheck:
    v = float(value)
    return AcceptanceCheck(name, v, threshold, bool(v == v and ok(v)))


def acceptance_checks(metrics: Mapping[str, Mapping[str, Any]]) -> tuple[AcceptanceCheck, ...]:
    """The acceptance inequalities on whichever runs are present.

    * ``cpa-off``: zero-phase effective ratio in [0.2, 0.4] (report eq. 5.2: 0.3), motion dies
      within ≈2 s without friction compensation (flywheel below the ratio threshold ≤ 3 s after
      the drill is removed; report §5.3: 1.5 s);
    * ``cpa-hysteresis``: |effective ratio| ≤ 0.03 in the zero phase;
    * staircase: RMS ratio error at least 10× smaller with the compensator;
    * ``cpa-both`` (identified friction feed-forward): controllable motion ≥ 20 s, tracking RMS
      ≤ 2 mrad, and no worse than ``cpa-friction``'s over its own controllable motion;
    * ``staircase-feedback`` (report §6.2 rec. 1, feed-forward + ratio feedback): RMS ratio error at
      most half of ``staircase-hysteresis``'s (feed-forward alone), and no step overshooting its
      level by more than 0.05 in ratio (``overshoot_max``, encoder increments).
    """
    out: list[AcceptanceCheck] = []
    off = metrics.get("cpa-off")
    if off:
        out.append(_check("cpa-off: zero-phase effective ratio", off["zero_phase_effective_ratio"],
                          lambda v: 0.2 <= v <= 0.4, "in [0.2, 0.4]"))
        out.append(_check("cpa-off: flywheel run-down without friction compensation, s",
                          off["flywheel_run_down_s"], lambda v: v <= 3.0, "<= 3 s (report: ≈1.5 s)"))
    hy = metrics.get("cpa-hysteresis")
    if hy:
        out.append(_check("cpa-hysteresis: |zero-phase effective ratio|", abs(hy["zero_phase_effective_ratio"]),
                          lambda v: v <= 0.03, "<= 0.03"))
    s_off, s_on = metrics.get("staircase-off"), metrics.get("staircase-hysteresis")
    if s_off and s_on:
        gain = s_off["ratio_error_rms"] / max(s_on["ratio_error_rms"], 1e-12)
        out.append(_check("staircase: RMS ratio error reduction factor", gain, lambda v: v >= 10.0, ">= 10"))
    s_fb = metrics.get("staircase-feedback")
    if s_fb and s_on:
        share = s_fb["ratio_error_rms"] / max(s_on["ratio_error_rms"], 1e-12)
        out.append(_check("staircase-feedback vs staircase-hysteresis: RMS ratio error ratio", share,
                          lambda v: v <= 0.5, "<= 0.5 (feedback halves the feed-forward's error)"))
    if s_fb and "overshoot_max" in s_fb:
        out.append(_check("staircase-feedback: largest overshoot of a step, ratio", s_fb["overshoot_max"],
                          lambda v: v <= 0.05, "<= 0.05"))
    both = metrics.get("cpa-both")
    if both:
        out.append(_check("cpa-both: controllable motion, s", both["controllable_motion_s"],
                          lambda v: v >= 20.0, ">= 20 s"))
        out.append(_check("cpa-both: load tracking RMS error, rad", both["tracking_rms_rad"],
                          lambda v: v <= 2e-3, "<= 0.002 rad"))
        fr = metrics.get("cpa-friction")
        if fr and fr["tracking_rms_rad"] == fr["tracking_rms_rad"]:
            out.append(_check("cpa-both vs cpa-friction: tracking RMS ratio", both["tracking_rms_rad"] / max(fr["tracking_rms_rad"], 1e-12),
                              lambda v: v <= 1.0, "<= 1 (no worse)"))
    return tuple(out)


#: Simulator truth logged for :func:`friction_energy_check` (names without ``truth_``).
ENERGY_TRUTH_CHANNELS = (
    "input_friction_torque_Nm",
    "output_friction_torque_Nm",
    "flywheel_velocity_rad_per_s",
    "load_velocity_rad_per_s",
)


def friction_energy_check(ds: Any) -> dict[str, float]:
    """Simulator check of the input motor's work against the friction energy it offset.

    Over the CPA motion phase (``phase_index`` 3): the energy the drive train actually lost to
    friction, ∫(T_in·ω_f + T_out·ω_l) dt, from the simulator's truth channels (what no real rig
    can measure; hence a *check*, kept out of the metrics module), and its ratio to the input
    motor's work ∫τ_drive·ω_f dt (commands and encoder estimates). Empty when the truth channels
    are not in the dataset.
    """
    cols = [f"truth_{c}" for c in ENERGY_TRUTH_CHANNELS]
    data = ds.data
    if not all(c in data.columns for c in cols):
        return {}
    import numpy as np

    motion = data["phase_index"].to_numpy() == 3
    if motion.sum() < 2:
        return {}
    t = data["t_s"].to_numpy()[motion]
    dt = np.diff(t, append=t[-1])
    loss = (data["truth_input_friction_torque_Nm"].to_numpy()[motion] * data["truth_flywheel_velocity_rad_per_s"].to_numpy()[motion]
            + data["truth_output_friction_torque_Nm"].to_numpy()[motion] * data["truth_load_velocity_rad_per_s"].to_numpy()[motion])
    work = data["drive_torque_Nm"].to_numpy()[motion] * data["flywheel_velocity_est_rad_per_s"].to_numpy()[motion]
    loss_J = float(np.sum(loss * dt))
    work_J = float(np.sum(work * dt))
    return {
        "truth_friction_loss_motion_J": loss_J,
        "drive_work_over_friction_loss": work_J / loss_J if loss_J > 0 else float("nan"),
    }


def _metrics_of(ds: Any) -> dict[str, Any]:
    from dhcvt.ident.validation_metrics import cpa_metrics, staircase_metrics

    if ds.experiment == "cpa":
        return cpa_metrics(ds)
    if ds.experiment == "staircase":
        return staircase_metrics(ds)
    raise InvalidParameterError(f"{ds.path}: no validation metrics for experiment {ds.experiment!r}")

