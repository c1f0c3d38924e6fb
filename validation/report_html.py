"""A self-contained HTML report of a validation (figures embedded as base64 PNG).

No template engine: the page is small, escaped with :func:`html.escape`, and readable offline.
"""

from __future__ import annotations

import base64
import html
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["SUMMARY_ROWS", "format_value", "summary_table_rows", "write_html_report"]

#: (metric key, label, unit, scale) of the summary table, in order.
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


def format_value(value: Any, scale: float = 1.0) -> str:
    """A short text for a table cell ("–" for missing or NaN)."""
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


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def write_html_report(
    path: str | os.PathLike[str],
    *,
    title: str,
    metrics: Mapping[str, Mapping[str, Any]],
    checks: Sequence[Mapping[str, Any]],
    figures: Sequence[str | os.PathLike[str]],
    sections: Sequence[tuple[str, str]] = (),
) -> str:
    """Write the report; return its path.

    Parameters
    ----------
    metrics : mapping label → metrics
        As in ``metrics.json`` (:mod:`acquisition.validation`).
    checks : sequence of mappings
        ``name``, ``value``, ``threshold``, ``passed``.
    figures : sequence of path-like
        PNG files to embed.
    sections : sequence of (heading, plain text)
        Further sections (fit summaries), shown as preformatted text.
    """
    header, rows = summary_table_rows(metrics)
    check_rows = [[c["name"], format_value(c["value"]), c["threshold"], "pass" if c["passed"] else "FAIL"] for c in checks]
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}"
        "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;"
        "text-align:right}td:first-child,th:first-child{text-align:left}img{max-width:100%}"
        "pre{background:#f4f4f4;padding:.6em;overflow-x:auto}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        "<h2>Acceptance checks</h2>",
        _table(["check", "value", "threshold", "result"], check_rows),
        "<h2>Metrics per run (encoder data only)</h2>",
        _table(header, rows),
    ]
    for heading, text in sections:
        parts.append(f"<h2>{html.escape(heading)}</h2><pre>{html.escape(text)}</pre>")
    parts.append("<h2>Figures</h2>")
    for fig in figures:
        data = base64.b64encode(Path(fig).read_bytes()).decode("ascii")
        name = html.escape(Path(fig).name)
        parts.append(f"<figure><img alt='{name}' src='data:image/png;base64,{data}'><figcaption>{name}</figcaption></figure>")
    parts.append("</body></html>")
    target = Path(path)
    tmp = target.with_name(target.name + ".tmp")
    tmp.write_text("\n".join(parts), encoding="utf-8")
    os.replace(tmp, target)
    return str(target)
