"""``report.html``: the validation as a document a reader can open offline, also on a phone.

Sections: acceptance checks, metrics per run, friction (each term with its 95 % interval and
unit), inertias identified beside the ones assumed, the hysteresis model choice, figures with
captions that say what to look at, and links to the files behind the numbers (no raw JSON on
the page). The tables come from :mod:`dhcvt.validation.report_tables`, shared with the terminal
summary.

Self-contained: figures embedded as ``data:`` URIs, the style sheet inline, no script and
nothing fetched. No template engine: the page is small and every text is escaped with
:func:`html.escape`. Each section is a ``<section id=...>`` (``checks``, ``metrics``,
``friction``, ``inertia``, ``model-choice``, ``figures``, ``files``) so tests and readers can
find it.
"""

from __future__ import annotations

import base64
import html
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from dhcvt.validation.report_tables import (
    SUMMARY_ROWS,
    Table,
    checks_table,
    format_value,
    friction_table,
    inertia_table,
    is_numeric,
    metrics_table,
    model_choice_table,
    summary_table_rows,
    target_run_table,
)

__all__ = ["FIGURE_CAPTIONS", "SUMMARY_ROWS", "figure_caption", "format_value", "summary_table_rows",
           "write_html_report"]

#: File-name ending → (title, what to look at), for the figures the pipeline draws.
FIGURE_CAPTIONS: tuple[tuple[str, str, str], ...] = (
    ("cpa.png", "Inertia-driven CPA runs (table 5.1), one colour per compensation",
     "Look at the bottom panel, the load tracking error in the motion phase (from 10 s): the run with both "
     "compensations should stay inside the ±20 mrad band for the whole phase. Without the friction "
     "feed-forward the flywheel (top panel) runs down within about 1.5 s and the motion stops; with the "
     "feed-forward alone the load swings further at each stroke (third panel). In the second panel, from "
     "the spin-up at 4 s to 10 s, the runs without the hysteresis compensator measure a ratio near 0.3 "
     "although 0 is commanded: the report's failure (eq. 5.2)."),
    ("staircase-ratio.png", "Static staircase: experimental against desired ratio (fig. 5.12)",
     "Look at the distance from the dotted diagonal and between the branches going up and down: "
     "without the compensator the two branches form the mechanism's hysteresis loop; with it both "
     "should lie on the diagonal."),
    ("staircase-hysteresis.png", "Motor angle against measured sphere angle at the held levels (fig. 5.13)",
     "Both runs trace the same loop of the mechanism: its width at one motor angle is the hysteresis the "
     "compensator inverts. Look at where the points land: with the compensator the motor goes past the loop "
     "on each reversal, so the sphere reaches the angle a level asks for from either side (figure 2 shows "
     "the resulting ratios)."),
    ("_friction_curves.png", "Identified friction torque against shaft velocity, per shaft",
     "The line is the fitted law, the band its 95 % interval. Look at whether the single coast-downs "
     "(thin lines) and the sweep levels (points with error bars) fall inside the band; a curve leaving it "
     "at low speed points to Stribeck friction the law leaves out."),
    ("_spin_downs.png", "Coast-downs: measured flywheel speed and the closed-form fits",
     "Each colour is one coast. The fitted curves should pass through the measured points down to the "
     "2 rad/s cut-off; a systematic bend away from them means the Coulomb + viscous law does not hold."),
    ("_residuals.png", "Angle residuals of the coast-down fits",
     "They should stay within about one encoder count (the quantisation step) and show no trend; a drift "
     "within a coast is friction the model does not describe."),
    ("_segments.png", "The parts of the friction datasets the fit used",
     "One panel per dataset: the flywheel speed, with each coast and spin-up the fit used shaded and "
     "labelled, and whether the plan's phases or the signals gave it. Look at whether each shaded coast "
     "is a clean deceleration with the drive off and the ratio held, and each spin-up a clean "
     "acceleration: a segment across a ratio change or the drive switching would bias the fit."),
    ("_torque.png", "IDIM-LS fit: measured and modelled motor torque",
     "Look at whether the modelled torque follows the measured one through the velocity reversals, "
     "where Coulomb friction changes sign; the relative error is in the title."),
    ("_friction.png", "IDIM-LS friction against motor velocity",
     "The jump at zero velocity is the Coulomb term, the slope the viscous one. Look at whether the "
     "points of both directions lie on the two branches of the fitted law."),
    ("-loop.png", "Static hysteresis: motor angle → sphere angle, measured and modelled",
     "Grey are the records the model was fitted on, blue the held-out record, red the chosen model's "
     "prediction on it. Look at the red curve following the blue loop, above all at the reversals."),
    ("-residuals.png", "Hysteresis model residuals, pair by pair",
     "The held-out part (blue) is the out-of-sample error the model was chosen on; it should look like "
     "noise of a fraction of a degree, without steps at the reversals."),
    ("-segments.png", "The parts of the hysteresis datasets the fit used",
     "One panel per dataset: the flywheel speed and the desired ratio (dashed), with the segments "
     "found shaded: held steps and sweeps. Look at whether the sweeps cover the plan's loops and ramps "
     "and the flywheel turns steadily through them: the sphere angle is measured from the ratio "
     "ω_load/ω_flywheel, so only while the flywheel turns."),
)

_CSS = """
:root{color-scheme:light}
*{box-sizing:border-box}
body{font:16px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;color:#1d1d1d;
 margin:0 auto;max-width:68rem;padding:0 1rem 3rem;overflow-wrap:break-word}
h1{font-size:1.55rem;line-height:1.25;margin:1.4rem 0 .5rem}
h2{font-size:1.2rem;margin:2.2rem 0 .4rem;padding-bottom:.2rem;border-bottom:1px solid #ddd}
p{margin:.5rem 0}
.lead{color:#444}
nav ol{margin:.4rem 0;padding-left:1.4rem;columns:2 14rem}
a{color:#0b5cad}
.scroll{overflow-x:auto;-webkit-overflow-scrolling:touch;margin:.6rem 0;border:1px solid #e0e0e0;border-radius:4px}
table{border-collapse:separate;border-spacing:0;font-size:.9rem;width:100%}
th,td{padding:.35rem .6rem;border-bottom:1px solid #e8e8e8;text-align:left;vertical-align:top}
th{background:#f4f4f4;font-weight:600}
td.num,th.num{text-align:right;font-variant-numeric:tabular-nums}
td.num{white-space:nowrap}
th.num{min-width:6rem}
td.text{min-width:11rem}
td.short{white-space:nowrap}
th{white-space:normal}
table.wide th:first-child,table.wide td:first-child{min-width:11rem;border-right:1px solid #e0e0e0}
td.pass{color:#17692f;font-weight:600;white-space:nowrap}
td.fail{color:#b3261e;font-weight:700;white-space:nowrap}
tr.fail td{background:#fdeceb}
tr.chosen td{background:#e6f0fb;font-weight:600}
.note{font-size:.88rem;color:#4a4a4a}
figure{margin:1.6rem 0}
figure img{display:block;max-width:100%;height:auto;border:1px solid #eee;margin:0 auto}
figcaption{font-size:.9rem;margin-top:.45rem}
figcaption b{display:block}
ul.files{padding-left:1.2rem}
ul.files code{font-size:.88rem}
@media (max-width:640px){
 body{font-size:15px;padding:0 .6rem 2rem}
 h1{font-size:1.3rem}
 th,td{padding:.3rem .45rem}
 table{font-size:.85rem}
}
"""

def figure_caption(path: str | os.PathLike[str]) -> tuple[str, str]:
    """(title, what to look at) of a figure file, from :data:`FIGURE_CAPTIONS` by its name's ending."""
    name = Path(path).name
    for ending, title, text in FIGURE_CAPTIONS:
        if name.endswith(ending):
            return title, text
    return Path(path).stem.replace("_", " ").replace("-", " "), ""


def _figure_rank(path: str | os.PathLike[str]) -> int:
    name = Path(path).name
    return next((i for i, (ending, _, _) in enumerate(FIGURE_CAPTIONS) if name.endswith(ending)), len(FIGURE_CAPTIONS))


def _esc(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _numeric_columns(table: Table) -> list[bool]:
    """Columns whose filled cells are mostly numbers (right-aligned, header included)."""
    out = []
    for j in range(len(table.header)):
        cells = [r[j] for r in table.rows if j < len(r) and r[j].strip() and r[j] != "–"]
        out.append(j > 0 and bool(cells) and 2 * sum(map(is_numeric, cells)) > len(cells))
    return out


def _cell(text: str, numeric: bool, tag: str = "td", extra: str = "") -> str:
    kind = "num" if numeric else ("text" if len(text) > 24 else ("short" if len(text) <= 16 else ""))
    classes = [c for c in (kind, extra) if c]
    cls = f" class='{' '.join(classes)}'" if classes else ""
    scope = " scope='col'" if tag == "th" else ""
    return f"<{tag}{scope}{cls}>{_esc(text)}</{tag}>"


def render_table(table: Table, *, wide: bool = False, result_column: int | None = None) -> str:
    """A table in a horizontally scrolling box, notes below it."""
    numeric = _numeric_columns(table)
    head = "".join(_cell(h, numeric[j], "th") for j, h in enumerate(table.header))
    body = []
    for i, row in enumerate(table.rows):
        classes = []
        if table.row_classes:
            classes.append(table.row_classes[i])
        if table.marked == i:
            classes.append("chosen")
        cls = f" class='{' '.join(classes)}'" if classes else ""
        cells = []
        for j, text in enumerate(row):
            if table.marked == i and j == 0 and text == "chosen":
                cells.append("<td class='short'>✓ chosen</td>")
            elif result_column is not None and j == result_column:
                cells.append(f"<td class='{'pass' if text == 'pass' else 'fail'}'>{_esc(text)}</td>")
            else:
                cells.append(_cell(text, numeric[j]))
        body.append(f"<tr{cls}>{''.join(cells)}</tr>")
    tcls = " class='wide'" if wide else ""
    out = f"<div class='scroll'><table{tcls}><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table></div>"
    for note in table.notes:
        out += f"<p class='note'>{_esc(note)}</p>"
    return out


def _relative(target: str | os.PathLike[str], base: Path) -> str:
    try:
        return Path(os.path.relpath(Path(target).resolve(), base.resolve())).as_posix()
    except ValueError:  # another drive (Windows)
        return Path(target).resolve().as_uri()


def _section(ident: str, heading: str, body: str) -> str:
    return f"<section id='{ident}'><h2>{_esc(heading)}</h2>{body}</section>"


def write_html_report(
    path: str | os.PathLike[str],
    *,
    title: str,
    metrics: Mapping[str, Mapping[str, Any]],
    checks: Sequence[Mapping[str, Any]],
    figures: Sequence[str | os.PathLike[str]],
    friction: Mapping[str, Any] | None = None,
    selection: Mapping[str, Any] | None = None,
    output_unit: str = "rad",
    assumed_inertia: Mapping[str, float] | None = None,
    files: Sequence[tuple[str | os.PathLike[str], str]] = (),
    intro: str = "",
    target_runs: Mapping[str, Mapping[str, Any]] | None = None,
) -> str:
    """Write the report; return its path.

    Parameters
    ----------
    metrics : mapping label → metrics
        ``runs`` of ``metrics.json`` (:mod:`dhcvt.validation.runs`).
    checks : sequence of mappings
        ``name``, ``value``, ``threshold``, ``passed``.
    figures : sequence of path-like
        PNG files to embed (captions and order from :data:`FIGURE_CAPTIONS`; others after them).
    friction : mapping, optional
        The friction document (``fit/friction.json``); gives the friction and inertia sections.
    selection : mapping, optional
        The hysteresis model choice (``provenance.selection`` of the compensator document):
        ``chosen``, ``reason`` and ``candidates`` with whatever scores they carry.
    output_unit : str
        Unit of the hysteresis model's output (its errors are in it; ``rad`` is shown as mrad).
    assumed_inertia : mapping, optional
        ``input``/``load`` inertias the friction fit assumed; default: read from the rig
        parameters of the friction document's source datasets.
    files : sequence of (path, description)
        Files to link (relative to the report) in the last section.
    intro : str
        A paragraph under the title.
    target_runs : mapping label → ``target_run``, optional
        What a real-time target reported of each run (the datasets' ``meta.json``): period timing
        and refused datagrams, one table.
    """
    target = Path(path)
    base = target.parent
    sections: list[tuple[str, str, str]] = []
    sections.append(("checks", "Acceptance checks", render_table(checks_table(checks), result_column=0)))
    sections.append(("metrics", "Metrics per run (encoder data only)",
                     render_table(metrics_table(metrics), wide=True)
                     + "<p class='note'>One run each, so no interval: four significant digits. Rows marked "
                       "“truth check” use the simulator's internal friction torques, which no real rig "
                       "records; every other number comes from encoder counts and logged commands.</p>"))
    if friction is not None:
        sections.append(("friction", "Friction", render_table(friction_table(friction))))
        inertia = inertia_table(friction, assumed_inertia)
        if inertia is not None:
            sections.append(("inertia", "Inertias: identified and assumed", render_table(inertia)))
    timing = target_run_table(target_runs or {})
    if timing is not None:
        sections.append(("target", "Target timing and refused datagrams", render_table(timing)))
    if selection is not None:
        sections.append(("model-choice", "Hysteresis model choice (held-out data)",
                         render_table(model_choice_table(selection, output_unit=output_unit))))
    fig_parts = []
    for i, fig in enumerate(sorted(figures, key=_figure_rank), start=1):
        data = base64.b64encode(Path(fig).read_bytes()).decode("ascii")
        heading, text = figure_caption(fig)
        fig_parts.append(
            f"<figure id='figure-{i}'><img alt='{_esc(heading)}' src='data:image/png;base64,{data}'>"
            f"<figcaption><b>Figure {i}. {_esc(heading)}.</b>{_esc(text)} "
            f"<span class='note'>(full size: <a href='{_esc(_relative(fig, base))}'>{_esc(Path(fig).name)}</a>)"
            "</span></figcaption></figure>"
        )
    if fig_parts:
        sections.append(("figures", "Figures", "".join(fig_parts)))
    if files:
        items = "".join(
            f"<li><a href='{_esc(_relative(p, base))}'><code>{_esc(_relative(p, base))}</code></a> – {_esc(d)}</li>"
            for p, d in files
        )
        sections.append(("files", "Files behind the numbers", f"<ul class='files'>{items}</ul>"))
    toc = "".join(f"<li><a href='#{ident}'>{_esc(heading)}</a></li>" for ident, heading, _ in sections)
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        "<meta name='viewport' content='width=device-width, initial-scale=1'>",
        f"<title>{_esc(title)}</title><style>{_CSS}</style></head><body>",
        f"<header><h1>{_esc(title)}</h1>" + (f"<p class='lead'>{_esc(intro)}</p>" if intro else "") + "</header>",
        f"<nav aria-label='contents'><ol>{toc}</ol></nav>",
        "<main>", *(_section(i, h, b) for i, h, b in sections), "</main>",
        "</body></html>",
    ]
    tmp = target.with_name(target.name + ".tmp")
    tmp.write_text("\n".join(parts), encoding="utf-8")
    os.replace(tmp, target)
    return str(target)
