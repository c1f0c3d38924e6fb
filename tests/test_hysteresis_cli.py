"""``dhcvt fit hysteresis --csv``, ``dhcvt apply`` and ``dhcvt export`` through ``main([...])``."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import types

import numpy as np
import pandas as pd
import pytest

from dhcvt import hysteresis as H
from dhcvt.cli import main
from dhcvt.hysteresis.parameters import PIParameters

PI = PIParameters(thresholds=(0.0, 2.0, 4.0, 8.0), weights=(1.0 / 201.6, 0.001, 0.0008, 0.0005), offset=0.1)


@pytest.fixture
def table(tmp_path, rng):
    t = np.linspace(0.0, 1.0, 6000)
    u = -32.5 + 80.0 * (1 - 0.7 * t) * np.sin(2 * np.pi * 4 * t)
    y = PI.evaluate(u, PI.virgin_state(u[0])) + rng.normal(0, 1e-4, u.size)
    path = tmp_path / "loop.csv"
    pd.DataFrame({"t_s": t, "motor_angle_rad": u, "sphere_angle_rad": y}).to_csv(path, index=False)
    return path, u, y


def test_fit_csv_writes_a_loadable_document(table, tmp_path, capsys):
    path, u, y = table
    out = tmp_path / "comp.json"
    code = main(["fit", "hysteresis", "--csv", str(path), "--input-col", "motor_angle_rad", "--output-col", "sphere_angle_rad", "--model", "pi", "--n-operators", "8", "--out", str(out)])
    assert code == 0
    doc = H.load_compensator(out)
    assert doc.model.model_type == "prandtl-ishlinskii" and doc.model.n_operators == 8
    assert (doc.input_unit, doc.output_unit) == ("rad", "rad")
    assert doc.fit_metrics.rmse_percent_of_span < 0.2  # thresholds off the true grid: 0.1 % of span
    src = doc.provenance["sources"][0]
    import hashlib

    assert src["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert "RMSE" in capsys.readouterr().out


def test_fit_csv_auto_model_reports_choice(table, tmp_path, capsys):
    path, _, _ = table
    out = tmp_path / "comp.json"
    assert main(["fit", "hysteresis", "--csv", str(path), "--input-col", "motor_angle_rad", "--output-col", "sphere_angle_rad", "--out", str(out)]) == 0
    assert "held-out" in capsys.readouterr().out
    assert "held-out" in json.loads(out.read_text())["provenance"]["model_choice"]


def test_fit_csv_missing_column_is_one_line_error(table, tmp_path, capsys):
    path, _, _ = table
    code = main(["fit", "hysteresis", "--csv", str(path), "--input-col", "motor_counts", "--output-col", "sphere_angle_rad", "--out", str(tmp_path / "c.json")])
    err = capsys.readouterr().err
    assert code == 1
    assert "column 'motor_counts' missing" in err and "motor_angle_rad" in err
    assert len(err.strip().splitlines()) == 1


def test_fit_needs_a_source(tmp_path, capsys):
    assert main(["fit", "hysteresis", "--out", str(tmp_path / "c.json")]) == 1
    assert "nothing to fit" in capsys.readouterr().err


def test_fit_datasets_calls_ident_function(tmp_path, monkeypatch):
    calls = {}

    def fake(paths, out, **kwargs):
        calls["args"] = (paths, out, kwargs)

    mod = types.ModuleType("dhcvt.ident.hysteresis_fit")
    mod.fit_hysteresis_datasets = fake
    monkeypatch.setitem(sys.modules, "dhcvt.ident.hysteresis_fit", mod)
    out = str(tmp_path / "c.json")
    assert main(["fit", "hysteresis", "runA", "runB", "--out", out, "--model", "modified-pi", "--n-operators", "6", "--holdout", "runA"]) == 0
    paths, out_arg, kwargs = calls["args"]
    assert paths == ["runA", "runB"] and out_arg == out
    assert kwargs == {"model": "modified-pi", "n_operators": [6], "holdout": "runA"}
    main(["fit", "hysteresis", "runA", "runB", "--out", out, "--check", "ignore"])
    assert calls["args"][2] == {"model": "auto", "check": "ignore"}


def test_fit_datasets_without_ident_function_is_a_clear_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "dhcvt.ident.hysteresis_fit", None)  # import raises ImportError
    assert main(["fit", "hysteresis", "runA", "--out", str(tmp_path / "c.json")]) == 1
    assert "fit_hysteresis_datasets" in capsys.readouterr().err


def test_apply_forward_and_inverse(table, tmp_path):
    path, u, y = table
    comp_path = tmp_path / "comp.json"
    H.save_compensator(comp_path, PI, input_name="motor_angle_rad", input_unit="rad", output_name="sphere_angle_rad", output_unit="rad", valid_input_range=(-120.0, 55.0))
    fwd = tmp_path / "fwd.csv"
    assert main(["apply", str(comp_path), "--csv", str(path), "--input-col", "motor_angle_rad", "--out", str(fwd)]) == 0
    out = pd.read_csv(fwd)
    np.testing.assert_allclose(out["sphere_angle_rad_model"], PI.evaluate(u, PI.virgin_state(u[0])), atol=1e-12)
    # inverse over the model output gives the input back
    pd.DataFrame({"sphere_target_rad": out["sphere_angle_rad_model"]}).to_csv(tmp_path / "targets.csv", index=False)
    inv = tmp_path / "inv.csv"
    assert main(["apply", str(comp_path), "--csv", str(tmp_path / "targets.csv"), "--input-col", "sphere_target_rad", "--inverse", "--out", str(inv)]) == 0
    back = pd.read_csv(inv)
    np.testing.assert_allclose(back["motor_angle_rad_command"], u, atol=1e-9)
    assert back["motor_angle_rad_command_clamped"].sum() == 0


def test_apply_rejects_bad_document(tmp_path, table, capsys):
    path, _, _ = table
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert main(["apply", str(bad), "--csv", str(path), "--input-col", "motor_angle_rad", "--out", str(tmp_path / "o.csv")]) == 1
    assert "CompensatorFormatError" in capsys.readouterr().err


def test_export_c_writes_compilable_source(tmp_path):
    comp_path = tmp_path / "comp.json"
    H.save_compensator(comp_path, PI, input_name="motor_angle_rad", input_unit="rad", output_name="sphere_angle_rad", output_unit="rad", valid_input_range=(-120.0, 55.0))
    out_dir = tmp_path / "c"
    assert main(["export", str(comp_path), "--c", str(out_dir), "--prefix", "ratio_comp"]) == 0
    assert (out_dir / "ratio_comp.h").exists() and (out_dir / "ratio_comp.c").exists()
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    subprocess.run([cc, "-std=c99", "-Wall", "-Werror", "-c", "-o", str(tmp_path / "o.o"), str(out_dir / "ratio_comp.c")], check=True, capture_output=True)
