"""``dhcvt fit friction`` in both modes, called through ``dhcvt.cli.main`` with ``tmp_path``."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from test_ident_friction import (  # tests/ is on sys.path (prepend import mode)
    spin_down_frame,
    write,
)
from test_ident_idim import DT_S, TRUTH, simulate_pd_log

from dhcvt.cli import main


@pytest.fixture(scope="module")
def pd_logs(tmp_path_factory):
    rng = np.random.default_rng(20261213)
    d = tmp_path_factory.mktemp("logs")
    paths = []
    for name in ("fit.csv", "val.csv"):
        t, q, tau = simulate_pd_log(rng, duration_s=12.0)
        pd.DataFrame({"t_s": t, "q_rad": q, "tau_Nm": tau}).to_csv(d / name, index=False)
        paths.append(d / name)
    return paths


def test_csv_mode_writes_the_issue_keys_and_figures(pd_logs, tmp_path, capsys):
    out = tmp_path / "f.json"
    rc = main(["fit", "friction", "--csv", str(pd_logs[0]), "--position-col", "q_rad", "--torque-col", "tau_Nm",
               "--validate-csv", str(pd_logs[1]), "--torque-delay-s", str(DT_S / 2), "--out", str(out)])
    assert rc == 0
    doc = json.loads(out.read_text())
    for key in ("inertia", "viscous", "coulomb", "offset"):
        assert doc[key]["value"] == pytest.approx(TRUTH[key], rel=0.02), key
        assert len(doc[key]["ci95"]) == 2
    assert doc["units"]["inertia"] == "kg·m²"
    assert 0 < doc["relative_error"] < 0.05
    assert 0 < doc["validation"]["relative_error"] < 0.05
    assert doc["fit"]["cutoff_hz"] > 0
    for fig in doc["figures"]:
        assert (tmp_path / fig.split("/")[-1]).stat().st_size > 1000
    assert "inertia" in capsys.readouterr().out


def test_csv_mode_asymmetric_flag(pd_logs, tmp_path):
    out = tmp_path / "a.json"
    assert main(["fit", "friction", "--csv", str(pd_logs[0]), "--position-col", "q_rad", "--torque-col", "tau_Nm",
                 "--asymmetric", "--no-figures", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert set(doc["coulomb"]) >= {"positive", "negative", "ci95"}
    assert doc["offset"]["fixed"] is True


@pytest.mark.parametrize(
    "argv_tail, message",
    [
        (["--position-col", "nope", "--torque-col", "tau_Nm"], "column 'nope' (--position-col) missing"),
        (["--position-col", "q_rad"], "--torque-col"),
    ],
)
def test_csv_mode_errors_are_one_line(pd_logs, tmp_path, capsys, argv_tail, message):
    rc = main(["fit", "friction", "--csv", str(pd_logs[0]), *argv_tail, "--out", str(tmp_path / "x.json")])
    assert rc == 1
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_csv_with_nan_is_named(tmp_path, capsys):
    p = tmp_path / "bad.csv"
    pd.DataFrame({"t_s": [0.0, 0.001, 0.002], "q": [0.0, float("nan"), 0.1], "tau": [0.0, 0.0, 0.0]}).to_csv(p, index=False)
    assert main(["fit", "friction", "--csv", str(p), "--position-col", "q", "--torque-col", "tau",
                 "--out", str(tmp_path / "x.json")]) == 1
    assert "column 'q' has a missing or non-numeric value at data row 2" in capsys.readouterr().err


def test_dataset_mode_writes_friction_document(tmp_path, capsys):
    rng = np.random.default_rng(7)
    ds = write(tmp_path, "sd", spin_down_frame(rng, ratios=(0.0, 1.0, -1.5), speeds=(30.0, 15.0)))
    out = tmp_path / "friction.json"
    assert main(["fit", "friction", str(ds.path), "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["format"] == "dhcvt-friction"
    assert doc["input"]["coulomb_torque_Nm"] == pytest.approx(0.3, rel=0.02)
    assert doc["input"]["viscous_Nm_s_per_rad"] == pytest.approx(0.004, rel=0.05)
    assert len(doc["input"]["ci95"]["coulomb_torque_Nm"]) == 2
    assert doc["output"]["coulomb_torque_Nm"] == pytest.approx(0.2, rel=0.05)
    assert doc["reconfiguration"] is None
    assert len(doc["figures"]) == 4 and doc["figures"][-1].endswith("_segments.png")  # curves, spin-downs, residuals, segments
    assert "input: coulomb" in capsys.readouterr().out


def test_dataset_mode_warning_is_printed(tmp_path, capsys):
    rng = np.random.default_rng(8)
    ds = write(tmp_path, "sd0", spin_down_frame(rng, speeds=(20.0,)))
    assert main(["fit", "friction", str(ds.path), "--no-figures", "--out", str(tmp_path / "f.json")]) == 0
    assert "dhcvt: warning: spin-downs at one |ratio| level only" in capsys.readouterr().err


def test_both_modes_at_once_is_an_error(tmp_path, capsys):
    assert main(["fit", "friction", "somedir", "--csv", "x.csv", "--out", str(tmp_path / "f.json")]) == 1
    assert "not both" in capsys.readouterr().err
