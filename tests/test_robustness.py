"""Robustness of a compensator over rigs drawn within tolerances: reproducible, the same on a
Dask cluster as in local processes, resumable after a kill, and a summary whose correlations
point at the parameter the failures depend on."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from dhcvt.cli import main
from dhcvt.validation.rig_sampling import Tolerance
from dhcvt.validation.robustness import StudyMismatchError, run_study, summarize_study

#: Very short plans: the mechanics of a study, not the acceptance numbers (those need the full runs).
STAIRCASE_SHORT = {"ratio_min": -0.5, "ratio_max": 0.5, "min_hold_s": 1.0, "max_hold_s": 2.0, "init_time_s": 3.0}
CPA_SHORT = {"motion_time_s": 2.0}
VARY = ["input_friction.coulomb_torque_Nm=±30%", "reconfiguration.gearbox_backlash_rad=±20%"]


@pytest.fixture(scope="module")
def compensator(tmp_path_factory):
    """A compensator fitted on an independent play-operator loop (not on the simulator): the
    sphere angle lags the nominal motor map by a play of 1.8° of sphere angle (report eq. 5.2)."""
    from dhcvt import hysteresis
    from dhcvt.hysteresis.play import play_operator

    N, phi0 = 201.57142857142856, 0.8712735655310914
    k = np.arange(4000)
    u = 140.0 * np.sin(2 * np.pi * k / 1000) * (1 - k / 5000)
    z, _ = play_operator(u, np.array([np.deg2rad(1.8) * N]))
    y = phi0 + z[:, 0] / N
    est = hysteresis.PrandtlIshlinskii(n_operators=8).fit(u, y)
    path = tmp_path_factory.mktemp("comp") / "comp.json"
    hysteresis.save_compensator(path, est, input_name="motor_angle_rad", input_unit="rad",
                                output_name="sphere_angle_rad", output_unit="rad")
    return path


def _study(out, compensator, n, **kw):
    return run_study(out, compensator=compensator, rig="as-built", tolerances=VARY, n=n, seed=5,
                     staircase_options=STAIRCASE_SHORT, cpa_options=CPA_SHORT, figures=False, **kw)


@pytest.mark.slow
def test_same_results_locally_and_on_a_dask_local_cluster(compensator, tmp_path):
    distributed = pytest.importorskip("distributed")
    local = _study(tmp_path / "local", compensator, 2, workers=2, keep_datasets=True)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = _study(tmp_path / "dask", compensator, 2, scheduler=client)
    assert [r["index"] for r in local.results] == [0, 1]
    for a, b in zip(local.results, remote.results, strict=True):
        assert a["metrics"] == b["metrics"] and a["factors"] == b["factors"] and a["seed"] == b["seed"]
        assert a["worker_pid"] != b["worker_pid"]
    # the two rigs differ (the draws did something) and the summary is computed from them
    assert local.results[0]["factors"] != local.results[1]["factors"]
    m = [r["metrics"]["cpa-off"]["zero_phase_effective_ratio"] for r in local.results]
    assert m[0] != m[1]
    assert local.summary["n_rigs"] == 2
    assert (tmp_path / "local" / "table.csv").read_text() == (tmp_path / "dask" / "table.csv").read_text()
    kept = sorted(p.name for p in (tmp_path / "local" / "runs" / "rig-0001").iterdir())
    assert kept == ["cpa-hysteresis", "cpa-off", "staircase-hysteresis", "staircase-off"]
    assert not (tmp_path / "dask" / "runs").exists()


def test_a_directory_with_another_study_is_refused(compensator, tmp_path):
    out = tmp_path / "s"
    out.mkdir()
    (out / "study.json").write_text(json.dumps({"format": "dhcvt-robustness", "n": 99}))
    with pytest.raises(StudyMismatchError, match="differs in"):
        _study(out, compensator, 1)
    other = tmp_path / "other"
    other.mkdir()
    (other / "x.txt").write_text("x")
    with pytest.raises(ValueError, match="holds no robustness study"):
        _study(other, compensator, 1)


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGKILL to every process", "SIGTERM to the study"])
def test_killed_study_resumes_and_runs_only_what_was_missing(compensator, tmp_path, capsys, how):
    out = tmp_path / "study"
    n = 6
    args = ["robustness", str(compensator), "--rig", "as-built", "--n", str(n), "--seed", "5", "--workers", "1",
            "--out", str(out), *[f"--vary={v}" for v in VARY],
            *[f"--staircase-option={k}={v}" for k, v in STAIRCASE_SHORT.items()],
            *[f"--cpa-option={k}={v}" for k, v in CPA_SHORT.items()]]
    proc = subprocess.Popen([sys.executable, "-m", "dhcvt", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    results = out / "results"
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and not (results.is_dir() and any(results.glob("*.json"))):
            assert proc.poll() is None, "the study ended before it was killed"
            time.sleep(0.2)
        assert any(results.glob("*.json")), "no result within the time limit"
        if how.startswith("SIGTERM"):
            proc.send_signal(signal.SIGTERM)  # the study alone: it must end its workers itself
            assert proc.wait(timeout=60) == 130
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline:
                try:
                    os.killpg(proc.pid, 0)
                except ProcessLookupError:
                    break  # no process of the study's group is left
                time.sleep(0.2)
            else:
                pytest.fail("worker processes outlived the interrupted study")
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the study and its worker processes
        except ProcessLookupError:
            pass
        proc.wait()
    first = {p.name: p.read_text() for p in results.glob("*.json")}
    assert 1 <= len(first) < n
    capsys.readouterr()
    assert main(args[:-1] + [args[-1]]) == 0
    text = capsys.readouterr().out
    assert f"{len(first)} of {n} rigs already done; running {n - len(first)}" in text
    assert f"({n - len(first)} run now, {len(first)} from before)" in text
    after = {p.name: p.read_text() for p in results.glob("*.json")}
    assert sorted(after) == [f"rig-{i:04d}.json" for i in range(n)]
    for name, content in first.items():
        assert after[name] == content  # finished results were kept, not run again
    assert (out / "report.html").is_file() and (out / "distributions.png").is_file()
    table = (out / "table.csv").read_text().splitlines()
    assert len(table) == n + 1 and table[0].startswith("rig,seed,factor:input_friction.coulomb_torque_Nm")


def _fake_result(i, factors, passed):
    return {"index": i, "seed": i, "factors": factors, "passed": passed, "passed_all": passed, "error": None,
            "metrics": {"cpa-hysteresis": {"zero_phase_effective_ratio": 0.01 * factors["b"]}},
            "checks": [{"name": "cpa-hysteresis: |zero-phase effective ratio|", "value": 0.0, "threshold": "",
                        "passed": passed}]}


def test_summary_points_at_the_parameter_failures_depend_on(tmp_path, rng):
    # an independent toy fleet: rigs fail exactly when their backlash factor exceeds 1.1
    tols = [Tolerance("a", 0.3), Tolerance("b", 0.2)]
    results = []
    for i in range(40):
        f = {"a": float(rng.uniform(0.7, 1.3)), "b": float(rng.uniform(0.8, 1.2))}
        results.append(_fake_result(i, f, passed=f["b"] <= 1.1))
    s = summarize_study(tmp_path, results, tols, figures=True)
    n_fail = sum(not r["passed"] for r in results)
    assert 0 < n_fail < 40
    assert s["pass_fraction"] == pytest.approx(1 - n_fail / 40)
    assert s["failures_correlate_most_with"] == "b"
    assert s["correlations"]["b"]["failure_correlation"] > 0.6
    assert abs(s["correlations"]["a"]["failure_correlation"]) < s["correlations"]["b"]["failure_correlation"]
    assert s["correlations"]["b"]["mean_factor_failed"] > 1.1 > s["correlations"]["b"]["mean_factor_passed"]
    assert s["metrics"]["cpa_hyst_zero_phase_ratio"]["n"] == 40
    assert {os.path.basename(p) for p in s["figures"]} == {"distributions.png", "failures.png"}
    # all passing: no correlation to report
    s2 = summarize_study(tmp_path, [_fake_result(i, {"a": 1.0 + i / 100, "b": 1.0}, True) for i in range(5)], tols,
                         figures=False)
    assert s2["failures_correlate_most_with"] is None and s2["pass_fraction"] == 1.0


def test_cli_robustness_bad_tolerance_is_one_line(compensator, tmp_path, capsys):
    assert main(["robustness", str(compensator), "--rig", "as-built", "--vary", "input_friction.coulomb_torque_Nm=30",
                 "--n", "2", "--out", str(tmp_path / "x")]) == 1
    err = capsys.readouterr().err
    assert "expected KEY=±P%" in err and len(err.strip().splitlines()) == 1
    assert main(["robustness", str(compensator), "--rig", "as-built", "--vary", "drive_train.nope=±3%",
                 "--n", "2", "--out", str(tmp_path / "y")]) == 1
    assert "drive_train.nope" in capsys.readouterr().err
