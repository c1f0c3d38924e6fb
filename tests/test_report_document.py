"""report.html as a document: tables instead of JSON, numbers rounded to their intervals, self-contained.

The documents fed to the report here are small hand-written ones (other candidates and scores
than the pipeline's, a Stribeck term, a failed check), read back with html.parser
(tests/html_report_reader.py) and compared with the documents' own numbers.
"""

from __future__ import annotations

import json
import re

import pytest
from html_report_reader import check_rounded, parse_uncertain, read_report
from hypothesis import assume, example, given
from hypothesis import strategies as st

from dhcvt.validation.report_html import write_html_report
from dhcvt.validation.uncertainty import format_interval, format_uncertain, rounding_exponent

# -- the rounding helper ------------------------------------------------------------------------

@pytest.mark.parametrize(
    ("value", "half", "text"),
    [
        (0.3000088, 0.000137, "0.3000 ± 0.0001"),
        (0.27000097, 0.00045, "0.2700 ± 0.0004"),
        (12.3456, 0.96, "12 ± 1"),  # 0.96 rounds to 1: the value goes to units, not tenths
        (-1.2345, 0.05, "-1.23 ± 0.05"),
        (0.0039994, 7.4e-6, "(3.999 ± 0.007) × 10⁻³"),
        (123456.0, 2000.0, "(1.23 ± 0.02) × 10⁵"),
        (1234.5, 96.0, "(1.2 ± 0.1) × 10³"),  # no trailing zero standing for a digit
        (-0.00004, 0.3, "0.0 ± 0.3"),  # no "-0.0"
    ],
)
def test_value_rounded_at_the_intervals_significant_digit(value, half, text):
    assert format_uncertain(value, half) == text


def test_without_a_usable_interval_four_significant_digits():
    assert format_uncertain(0.123456, 0.0) == "0.1235"
    assert format_uncertain(0.123456, float("nan")) == "0.1235"
    assert format_uncertain(float("nan"), 0.1) == "–"
    with pytest.raises(ValueError, match="half_width"):
        rounding_exponent(-1.0)


def test_asymmetric_interval_written_as_its_ends():
    assert format_interval(1.00, 0.95, 1.05) == "1.00 ± 0.05"
    assert format_interval(1.0, 0.9, 1.5) == "1.0 (0.9 … 1.5)"


@given(
    value=st.floats(min_value=-1e7, max_value=1e7, allow_nan=False),
    half=st.floats(min_value=1e-9, max_value=1e6, allow_nan=False),
)
@example(value=4194304.0, half=0.15)  # 0.15 lies a hair below 0.15 and rounds to 0.1; value ± 0.15 is inexact
def test_any_value_reads_back_within_half_a_rounding_unit(value, half):
    assume(half > 1e-9 * abs(value))  # intervals resolvable in a double
    text = format_uncertain(value, half)
    check_rounded(text, value, value - half, value + half)


# -- the report ---------------------------------------------------------------------------------

def _png(path, colour):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(2, 1.5))
    ax.plot([0, 1], [0, 1], color=colour)
    fig.savefig(path, dpi=40)
    plt.close(fig)
    return str(path)


METRICS = {
    "spin-off": {"tracking_rms_rad": 0.0123456, "controllable_motion_s": 1.5, "hysteresis_compensation": False,
                 "friction_compensation": False},
    "spin-on": {"tracking_rms_rad": 0.00098765, "controllable_motion_s": 30.0, "hysteresis_compensation": True,
                "friction_compensation": True},
}
CHECKS = [
    {"name": "spin-on: tracking RMS, rad", "value": 0.00098765, "threshold": "<= 0.001 rad", "passed": True},
    {"name": "spin-off: controllable motion, s", "value": 1.5, "threshold": ">= 20 s", "passed": False},
]
FRICTION = {
    "format": "dhcvt-friction",
    "input": {"shaft": "flywheel", "coulomb_torque_Nm": 0.1234567, "viscous_Nm_s_per_rad": 2.2e-4,
              "ci95": {"coulomb_torque_Nm": [0.1204567, 0.1264567], "viscous_Nm_s_per_rad": [1.9e-4, 2.5e-4],
                       "stribeck_torque_Nm": [0.01, 0.03]},
              "stribeck_torque_Nm": 0.02, "stribeck_velocity_rad_per_s": 0.4,
              "n_points": 4, "residual_rms_Nm": 0.002, "method": "test coasts"},
    "output": None,
    "reconfiguration": {"shaft": "motor", "coulomb_torque_Nm": 0.0567, "viscous_Nm_s_per_rad": 0.00123,
                        "ci95": {"coulomb_torque_Nm": [0.0517, 0.0617], "viscous_Nm_s_per_rad": [0.00103, 0.00143]},
                        "n_points": 3, "residual_rms_Nm": 0.001, "method": "test sweeps"},
    "inertia": {"input_inertia_kg_m2": 0.021, "input_ci95": [0.020, 0.022], "load_inertia_kg_m2": None,
                "load_ci95": None, "n_spin_ups": 2, "relative_error": 0.01},
    "sources": [],
}
SELECTION = {
    "chosen": "toy(width=2)",
    "reason": "toy(width=2) scores best on the held-out half",
    "candidates": [
        {"label": "toy(width=1)", "kind": "toy", "options": {"width": 1}, "n_parameters": 2,
         "holdout_rmse": 0.004, "holdout_score": 7.5, "holdout_error_percent_of_range": 12.5, "tune_time_s": 0.5},
        {"label": "toy(width=2)", "kind": "toy", "options": {"width": 2}, "n_parameters": 3,
         "holdout_rmse": 0.002, "holdout_score": 3.25, "holdout_error_percent_of_range": 6.25, "tune_time_s": 0.75},
    ],
}


@pytest.fixture
def report(tmp_path):
    figs = [_png(tmp_path / "cpa.png", "r"), _png(tmp_path / "friction_spin_downs.png", "b"),
            _png(tmp_path / "odd name.png", "g")]
    data = tmp_path / "fit" / "friction.json"
    data.parent.mkdir()
    data.write_text(json.dumps(FRICTION))
    path = write_html_report(tmp_path / "report.html", title="toy <rig>", metrics=METRICS, checks=CHECKS,
                             figures=figs, friction=FRICTION, selection=SELECTION,
                             assumed_inertia={"input": 0.02, "load": 0.001},
                             files=[(data, "the friction document")])
    text = open(path, encoding="utf-8").read()
    return text, read_report(text)


def test_page_is_self_contained_and_has_no_raw_json(report):
    text, page = report
    assert "pre" not in page.tags and "script" not in page.tags and "link" not in page.tags
    assert '"coulomb_torque_Nm"' not in text and "ci95" not in text
    for tag, attrs in page.attrs_seen:
        for key in ("src", "href"):
            if key in attrs:
                assert not attrs[key].startswith(("http:", "https:", "//")), (tag, attrs[key])
    assert all(f["src"].startswith("data:image/png;base64,") for f in page.sections["figures"].figures)
    assert "&lt;rig&gt;" in text  # the title is escaped


def test_readable_on_a_narrow_window(report):
    text, page = report
    assert any(tag == "meta" and a.get("name") == "viewport" and "width=device-width" in a.get("content", "")
               for tag, a in page.attrs_seen)
    tables = [t for s in page.sections.values() for t in s.tables]
    assert tables and all(t.in_scroll_box for t in tables)
    assert re.search(r"\.scroll\{[^}]*overflow-x:auto", page.style)
    assert re.search(r"img\{[^}]*max-width:100%", page.style)
    assert "@media (max-width:" in page.style


def test_checks_and_metrics_sections(report):
    _, page = report
    (checks,) = page.sections["checks"].tables
    assert [r[checks.column("check")] for r in checks.rows] == [c["name"] for c in CHECKS]
    assert [r[checks.column("result")] for r in checks.rows] == ["pass", "FAIL"]
    assert checks.row_classes[1] == "fail"
    (table,) = page.sections["metrics"].tables
    assert table.header[2:] == list(METRICS)
    row = next(r for r in table.rows if r[0].startswith("motion phase: load tracking error RMS"))
    for label, cell in zip(METRICS, row[2:], strict=True):
        assert float(cell) == pytest.approx(1e3 * METRICS[label]["tracking_rms_rad"], rel=5e-4)
    flags = next(r for r in table.rows if r[0] == "hysteresis compensator")
    assert flags[2:] == ["off", "on"]


def test_friction_table_with_intervals_units_method_and_counts(report):
    _, page = report
    (table,) = page.sections["friction"].tables
    assert table.column("Coulomb") and "N·m" in table.header[table.column("Coulomb")]
    assert "N·m·s/rad" in table.header[table.column("viscous")]
    by_name = {r[0]: r for r in table.rows}
    assert set(by_name) == {"input", "reconfiguration"}  # output is null: said in a note instead
    assert "output" in page.sections["friction"].text
    for name, key in (("input", "input"), ("reconfiguration", "reconfiguration")):
        doc, row = FRICTION[key], by_name[name]
        for column, field in (("Coulomb", "coulomb_torque_Nm"), ("viscous", "viscous_Nm_s_per_rad")):
            check_rounded(row[table.column(column)], doc[field], *doc["ci95"][field])
        assert row[table.column("method")] == doc["method"]
        assert row[table.column("from")].startswith(str(doc["n_points"]))
    assert by_name["input"][table.column("from")] == "4 coasts"
    assert by_name["reconfiguration"][table.column("from")] == "3 sweep levels"
    check_rounded(by_name["input"][table.column("Stribeck")], 0.02, 0.01, 0.03)
    assert by_name["reconfiguration"][table.column("Stribeck")] == "–"


def test_inertias_identified_beside_assumed(report):
    _, page = report
    (table,) = page.sections["inertia"].tables
    (row,) = table.rows  # no load inertia identified
    check_rounded(row[table.column("identified")], 0.021, 0.020, 0.022)
    assert float(row[table.column("assumed")]) == pytest.approx(0.02)
    v, h, _ = parse_uncertain(row[table.column("difference")])
    assert v == pytest.approx(5.0, abs=0.5) and h == pytest.approx(5.0, abs=0.5)


def test_model_choice_table_follows_the_selection_record(report):
    _, page = report
    section = page.sections["model-choice"]
    (table,) = section.tables
    assert len(table.rows) == len(SELECTION["candidates"])
    assert not any(h.startswith("held-out max error") for h in table.header)  # not in the record
    rms = table.column("held-out RMS")
    assert "mrad" in table.header[rms]
    score = table.column("holdout score")  # a score this report does not know by name
    # unknown keys read by their endings: a percentage is not scaled to mrad, a time is in s
    percent = table.column("holdout error, % of range")
    seconds = table.column("tune time, s")
    for row, cand in zip(table.rows, SELECTION["candidates"], strict=True):
        assert float(row[rms]) == pytest.approx(1e3 * cand["holdout_rmse"])
        assert float(row[score]) == pytest.approx(cand["holdout_score"])
        assert float(row[percent]) == pytest.approx(cand["holdout_error_percent_of_range"])
        assert float(row[seconds]) == pytest.approx(cand["tune_time_s"])
        assert row[table.column("options")] == f"width {cand['options']['width']}"
    chosen = [i for i, c in enumerate(table.row_classes) if "chosen" in c]
    assert chosen == [1] and "chosen" in table.rows[1][0]
    assert SELECTION["reason"] in section.text


def test_every_figure_has_a_caption_and_files_are_linked(report, tmp_path):
    _, page = report
    figures = page.sections["figures"].figures
    assert len(figures) == 3
    for f in figures[:2]:
        assert "look" in f["caption"].lower() or "should" in f["caption"].lower(), f["caption"]
    assert "odd name" in figures[2]["caption"]
    links = page.sections["files"].links
    assert links == ["fit/friction.json"]
    assert (tmp_path / links[0]).is_file()
