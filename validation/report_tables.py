"""The tables of the report, as plain text cells: shared by ``report.html`` and the terminal summary.

Each builder reads one of the documents the pipeline writes and returns a :class:`Table`:

* :func:`checks_table`, :func:`metrics_table` — ``validation/metrics.json``;
* :func:`friction_table`, :func:`inertia_table` — ``fit/friction.json`` (``dhcvt fit friction``)
  and, for the inertias the fit assumed, the rig parameters recorded in its source datasets;
* :func:`model_choice_table` — the ``selection`` record of ``fit/compensator.json``
  (``dhcvt fit hysteresis``): whatever candidates and scores it carries.

Estimates with a 95 % interval are written rounded to it (:mod:`dhcvt.validation.uncertainty`);
single measurements without an interval get four significant digits.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dhcvt.validation.uncertainty import format_interval, format_uncertain

__all__ = [
    "SUMMARY_ROWS",
    "Table",
    "assumed_inertias",
    "checks_table",
    "format_value",
    "friction_table",
    "is_numeric",
    "inertia_table",
    "metrics_table",
    "model_choice_table",
    "summary_table_rows",
    "target_run_table",
]

#: (metric key, label, unit, scale) of the metrics table, in order.
SUMMARY_ROWS: tuple[tuple[str, str, str, float], ...] = (
    ("zero_phase_effective_ratio", "zero-ratio phase: effective ratio Δθ_load/Δθ_flywheel", "", 1.0),
    ("zero_phase_load_travel_rad", "zero-ratio phase: load travel", "rad", 1.0),
    ("flywheel_run_down_s", "motion phase: flywheel above 2 rad/s for", "s", 1.0),
    ("controllable_motion_s", "motion phase: controllable motion (|e| ≤ 20 mrad)", "s", 1.0),
    ("tracking_rms_rad", "motion phase: load tracking error RMS", "mrad", 1e3),
    ("tracking_max_rad", "motion phase: load tracking error max", "mrad", 1e3),
    ("flywheel_energy_at_motion_start_J", "flywheel energy at motion start", "J", 1.0),
    ("drive_work_motion_J", "input motor work during motion", "J", 1.0),
    ("truth_friction_loss_motion_J", "friction loss during motion (simulator truth check)", "J", 1.0),
    ("drive_work_over_friction_loss", "input motor work / friction loss (truth check)", "", 1.0),
    ("ratio_error_rms", "staircase: ratio error RMS", "", 1.0),
    ("ratio_error_max", "staircase: ratio error max", "", 1.0),
    ("loop_width_at_zero", "staircase: loop width at r = 0", "", 1.0),
    ("overshoot_max", "staircase: largest overshoot of a step", "", 1.0),
)


@dataclass(frozen=True)
class Table:
    """Header, rows of text cells, an optional row to mark (``marked``) and notes below it."""

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    marked: int | None = None
    notes: tuple[str, ...] = field(default=())
    #: per-row CSS class names for the HTML ("pass"/"fail" of the checks), same length as rows or empty
    row_classes: tuple[str, ...] = field(default=())


_NUMERIC = re.compile(
    r"^\(?[-+]?[\d.]+(?:e[-+]?\d+)?(?:\s*±\s*[\d.]+\)?(?:\s*×\s*10[⁻⁰¹²³⁴⁵⁶⁷⁸⁹]+)?)?"
    r"(?:\s*\([-\d.]+\s*…\s*[-\d.]+\))?$|^[–-]?$"
)


def is_numeric(text: str) -> bool:
    """True for a number cell as this module writes them (``1.2``, ``0.30 ± 0.01``, ``(4 ± 1) × 10⁻³``, ``–``)."""
    return bool(_NUMERIC.match(text.strip()))


def format_value(value: Any, scale: float = 1.0) -> str:
    """A short text for a table cell: four significant digits ("–" for missing or NaN)."""
    if isinstance(value, bool) or value is None:
        return "–" if value is None else str(value)
    if isinstance(value, (int, float)):
        v = float(value) * scale
        return "–" if math.isnan(v) else f"{v:.4g}"
    return str(value)


def summary_table_rows(metrics: Mapping[str, Mapping[str, Any]]) -> tuple[list[str], list[list[str]]]:
    """Header and rows (label, unit, one cell per run) of the metrics present in any run."""
    labels = list(metrics)
    rows = []
    for key, text, unit, scale in SUMMARY_ROWS:
        if not any(key in m for m in metrics.values()):
            continue
        rows.append([text, unit] + [format_value(metrics[r].get(key), scale) if key in metrics[r] else "" for r in labels])
    return ["metric", "unit"] + labels, rows


def metrics_table(metrics: Mapping[str, Mapping[str, Any]]) -> Table:
    """Metrics per run (``metrics.json`` ``runs``), with the compensation each run had on top."""
    header, rows = summary_table_rows(metrics)
    labels = list(metrics)

    def flag(label: str, key: str) -> str:
        value = metrics[label].get(key)
        return "" if value is None else ("on" if value else "off")

    top = []
    for key, text in (("hysteresis_compensation", "hysteresis compensator"),
                      ("friction_compensation", "friction feed-forward")):
        if any(key in metrics[r] for r in labels):
            top.append([text, ""] + [flag(r, key) for r in labels])
    return Table(tuple(header), tuple(tuple(r) for r in top + rows))


def target_run_table(target_runs: Mapping[str, Mapping[str, Any]]) -> Table | None:
    """Per run on a real-time target: its period timing (wake-up latency p99/max, execution max,
    overruns, scheduling) and the datagrams it refused; None when no run reports one."""
    rows = []
    for label, run in target_runs.items():
        timing, stats = run.get("timing") or {}, run.get("stats") or {}
        if not timing and not stats:
            continue
        lat, ex = timing.get("wake_latency_us") or {}, timing.get("execution_us") or {}
        sched = ("SCHED_FIFO" if timing.get("sched_fifo") else "normal") if timing else "–"
        refused = sum(int(stats.get(k, 0)) for k in ("busy", "foreign", "auth_failed", "replayed"))
        rows.append((label, str(timing.get("periods", "–")), str(timing.get("overruns", "–")),
                     str(lat.get("p99", "–")), str(lat.get("max", "–")), str(ex.get("max", "–")), sched,
                     str(refused)))
    if not rows:
        return None
    return Table(("run", "periods", "overruns", "wake-up p99 (µs)", "wake-up max (µs)", "execution max (µs)",
                  "scheduling", "datagrams refused"), tuple(rows),
                 notes=("Measured by the target on its own clock for every period of the run (wake-up latency: "
                        "woken − scheduled start; overrun: a period's work ended after the next period's start).",))


def checks_table(checks: Sequence[Mapping[str, Any]]) -> Table:
    """The acceptance checks: pass/FAIL (first, so a narrow window shows it), name, measured value, threshold."""
    rows = tuple(("pass" if c["passed"] else "FAIL", str(c["name"]), format_value(c["value"]), str(c["threshold"]))
                 for c in checks)
    classes = tuple("pass" if c["passed"] else "fail" for c in checks)
    n_pass = sum(bool(c["passed"]) for c in checks)
    return Table(("result", "check", "value", "threshold"), rows, notes=(f"{n_pass} of {len(rows)} checks passed.",),
                 row_classes=classes)


# -- friction --------------------------------------------------------------------------------

#: Section of the friction document → (what, shaft), in the order of the table.
FRICTION_SECTIONS: tuple[tuple[str, str, str], ...] = (
    ("input", "input", "flywheel"),
    ("output", "output", "load"),
    ("reconfiguration", "reconfiguration", "motor"),
)


def _ci(section: Mapping[str, Any], key: str) -> str:
    value = section.get(key)
    interval = (section.get("ci95") or {}).get(key)
    if not isinstance(value, (int, float)):
        return "–"
    if not (isinstance(interval, Sequence) and len(interval) == 2):
        return format_value(value)
    return format_interval(float(value), float(interval[0]), float(interval[1]))


def friction_table(doc: Mapping[str, Any]) -> Table:
    """One row per identified shaft: Coulomb and viscous terms with their 95 % intervals, method,
    number of coasts or sweep levels and the fit residual (``fit/friction.json``)."""
    stribeck = any(isinstance(doc.get(s), Mapping) and "stribeck_torque_Nm" in doc[s] for s, _, _ in FRICTION_SECTIONS)
    header = ["friction", "shaft", "Coulomb F_c, N·m", "viscous F_v, N·m·s/rad"]
    if stribeck:
        header.append("Stribeck excess F_s, N·m")
    header += ["from", "residual RMS, N·m", "method"]
    rows = []
    missing = []
    for key, what, shaft in FRICTION_SECTIONS:
        sec = doc.get(key)
        if not isinstance(sec, Mapping):
            missing.append(what)
            continue
        n = int(sec.get("n_points", 0))
        source = f"{n} sweep level{'s' * (n != 1)}" if sec.get("shaft", shaft) == "motor" else f"{n} coast{'s' * (n != 1)}"
        row = [what, str(sec.get("shaft", shaft)), _ci(sec, "coulomb_torque_Nm"), _ci(sec, "viscous_Nm_s_per_rad")]
        if stribeck:
            row.append(_ci(sec, "stribeck_torque_Nm") if "stribeck_torque_Nm" in sec else "–")
        row += [source, format_value(sec.get("residual_rms_Nm")), str(sec.get("method", ""))]
        rows.append(tuple(row))
    notes = ["Values ± the half-width of their 95 % confidence interval, rounded to its first significant digit; "
             "T(ω) = F_c·sign(ω) + F_v·ω at the shaft named."]
    if missing:
        notes.append("Not identified from these datasets: " + ", ".join(missing) + " friction.")
    return Table(tuple(header), tuple(rows), notes=tuple(notes))


def assumed_inertias(doc: Mapping[str, Any]) -> dict[str, float] | None:
    """The inertias the friction fit used, from the rig parameters its first readable source recorded.

    ``{"input": J_in, "load": J_load}`` with J_in the flywheel-side inertia and J_load the load disc
    plus the fixed hemisphere (kg·m², as :mod:`dhcvt.ident.coast_down` combines them), or None.
    """
    for source in doc.get("sources") or ():
        try:
            meta = json.loads((Path(source) / "meta.json").read_text(encoding="utf-8"))
            train = meta["rig"]["parameters"]["drive_train"]
            return {
                "input": float(train["flywheel_inertia_kg_m2"]),
                "load": float(train["load_inertia_kg_m2"]) + float(train.get("fixed_hemisphere_inertia_kg_m2", 0.0)),
            }
        except (OSError, KeyError, TypeError, ValueError):
            continue
    return None


def _scaling_note(used: Any) -> str:
    """Which inertia scaled the friction torques (the friction document's ``inertia_used``)."""
    if isinstance(used, Mapping) and used.get("source") == "identified":
        return ("The friction torques above are scaled with the identified input inertia "
                f"({format_value(float(used['input_inertia_kg_m2']))} kg·m²); the assumed one is beside it.")
    return "The friction torques above are scaled with the assumed inertias (the rig parameters)."


def inertia_table(doc: Mapping[str, Any], assumed: Mapping[str, float] | None = None) -> Table | None:
    """Inertias identified from the drill's spin-ups beside the ones the friction fit assumed."""
    inertia = doc.get("inertia")
    if not isinstance(inertia, Mapping):
        return None
    if assumed is None:
        assumed = assumed_inertias(doc) or {}
    rows = []
    for key, name, ci_key, what in (
        ("input", "input_inertia_kg_m2", "input_ci95", "J_in, flywheel side"),
        ("load", "load_inertia_kg_m2", "load_ci95", "J_load, load disc + fixed hemisphere"),
    ):
        value = inertia.get(name)
        if not isinstance(value, (int, float)):
            continue
        ci = inertia.get(ci_key)
        identified = format_interval(value, *ci) if ci else format_value(value)
        ref = assumed.get(key)
        if ref:
            if ci:
                diff = format_uncertain(100.0 * (value / ref - 1.0), 50.0 * (ci[1] - ci[0]) / ref)
            else:
                diff = format_value(100.0 * (value / ref - 1.0))
            rows.append((what, identified, format_value(ref), diff))
        else:
            rows.append((what, identified, "–", "–"))
    notes = (
        f"From {inertia.get('n_spin_ups', 0)} spin-ups, τ_drive = J·(ω̇ + α + β·ω) with J = J_in + r²·J_load; "
        f"relative residual {format_value(100.0 * float(inertia.get('relative_error', float('nan'))))} %. "
        + _scaling_note(doc.get("inertia_used")),
    )
    return Table(("inertia", "identified, kg·m²", "assumed, kg·m²", "difference, %"), tuple(rows), notes=notes)


# -- hysteresis model choice ----------------------------------------------------------------

#: Known per-candidate scores: key → (column label, True if in the model's output unit).
KNOWN_SCORES: dict[str, tuple[str, bool]] = {
    "train_rmse": ("fit RMS", True),
    "holdout_rmse": ("held-out RMS", True),  # cross-validated: each part predicted by a fit without it
    "holdout_max_abs_error": ("held-out max error", True),
    "holdout_fit_percent": ("held-out fit, %", False),
    "holdout_rmse_percent_of_span": ("held-out RMS, % of span", False),
    "holdout_max_abs_error_percent_of_span": ("held-out max error, % of span", False),
    "fit_time_s": ("fit time, s", False),
}


def _score_label(key: str) -> tuple[str, bool]:
    """Column label of a per-candidate score and whether it is in the model's output unit.

    Unknown keys are read by their endings, as the project names quantities: ``…_percent…`` a
    percentage, ``…_s`` seconds, ``…rmse…``/``…error…`` an error in the output unit.
    """
    if key in KNOWN_SCORES:
        return KNOWN_SCORES[key]
    if "percent" in key:
        text = key.replace("_percent_of_span", ", % of span").replace("_percent", ", %")
        return text.replace("_", " "), False
    if key.endswith("_s"):
        return key[:-2].replace("_", " ") + ", s", False
    return key.replace("_", " "), any(w in key for w in ("rmse", "error"))

_NOT_SCORES = {"label", "kind", "options", "n_parameters"}


def _score_columns(candidates: Sequence[Mapping[str, Any]]) -> list[str]:
    """The numeric per-candidate entries, known ones first in their order, then any others."""
    present: list[str] = []
    for c in candidates:
        for k, v in c.items():
            if k in _NOT_SCORES or k in present:
                continue
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                present.append(k)
    known = [k for k in KNOWN_SCORES if k in present]
    return known + [k for k in present if k not in KNOWN_SCORES]


def _options_text(options: Any) -> str:
    if not isinstance(options, Mapping) or not options:
        return "–"
    return ", ".join(f"{k} {format_value(v)}" for k, v in options.items())


def model_choice_table(selection: Mapping[str, Any], *, output_unit: str = "rad") -> Table:
    """The hysteresis candidates with their parameters and held-out scores; the chosen one marked.

    Columns follow what the selection record carries: every numeric entry of the candidates
    (known scores with readable names; errors in the model's output unit, rad shown as mrad).
    """
    candidates = list(selection.get("candidates") or ())
    scores = _score_columns(candidates)
    in_mrad = output_unit == "rad"
    header = ["", "model", "options", "parameters"]
    for k in scores:
        label, in_output_unit = _score_label(k)
        if in_output_unit:
            label += ", mrad" if in_mrad else f", {output_unit}"
        header.append(label)
    chosen_label = selection.get("chosen")
    marked = None
    rows = []
    for i, c in enumerate(candidates):
        is_chosen = c.get("label") == chosen_label
        if is_chosen and marked is None:
            marked = i
        kind = str(c.get("kind", c.get("label", ""))) + (" (not ranked)" if c.get("undetermined") else "")
        row = ["chosen" if is_chosen else "", kind, _options_text(c.get("options")),
               format_value(c.get("n_parameters"))]
        for k in scores:
            in_output_unit = _score_label(k)[1]
            value = c.get(k)
            row.append(format_value(value, 1e3 if (in_output_unit and in_mrad) else 1.0) if value is not None else "–")
        rows.append(tuple(row))
    reason = str(selection.get("reason", "")).strip()
    if reason and not reason.endswith("."):
        reason += "."
    notes = [f"Why: {reason}"] if reason else []
    if selection.get("cross_validation"):
        notes.append(f"Held out: {selection['cross_validation']}.")
    notes += [f"{c.get('label')}: not ranked, {c['undetermined']}." for c in candidates if c.get("undetermined")]
    return Table(tuple(header), tuple(rows), marked=marked, notes=tuple(notes))
