"""Friction from datasets (ident.friction).

The synthetic datasets here are this file's own truth: coast-downs integrated with scipy's
``solve_ivp`` from (J_in + r²·J_load)·ω̇ = −T_in(ω) − r·T_out(r·ω), with smooth Coulomb
(tanh, 0.01 rad/s), viscous and a Stribeck excess below 0.5 rad/s, read by 2000 count/rev
encoders on 16-bit counters (so they wrap); and constant-velocity motor sweeps
τ = ±(F_c + F_v·v) + g(θ) + noise. The default friction values are those of the ``as-built``
rig file (acquisition/rigs/as-built.toml, input: F_c = 0.3 N·m, F_v = 0.004 N·m·s/rad; output:
0.2, 0.002).
"""

from __future__ import annotations

import ast
import math
import pathlib
import warnings

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import solve_ivp

from dhcvt.datasets.dataset import read_dataset, write_dataset
from dhcvt.ident.errors import DatasetError, IdentificationError
from dhcvt.ident.friction import (
    CoastDownFit,
    FrictionFitWarning,
    FrictionResult,
    coast_down_angle_rad,
    fit_coast_down,
    fit_friction,
)

CPR = 2000
BITS = 16
DT_S = 1e-3
J_IN = 0.0155
J_LOAD = 0.00077
IN = dict(fc=0.3, fv=0.004, fs=0.05, vs=0.5)
OUT = dict(fc=0.2, fv=0.002, fs=0.0, vs=0.5)


def _friction(w: float, p: dict) -> float:
    return (p["fc"] + p["fs"] * math.exp(-((w / p["vs"]) ** 2))) * math.tanh(w / 0.01) + p["fv"] * w


def _counts(angle: np.ndarray, sub: float) -> np.ndarray:
    return (np.floor(angle * CPR / (2 * np.pi) + sub).astype(np.int64)) % (1 << BITS)


def spin_down_frame(rng, ratios=(0.0,), speeds=(36.65, 25.0, 15.0), inp=IN, out=OUT,
                    drill_torque_Nm=None) -> pd.DataFrame:
    """Rest → spin-up → coast (integrated) → rest, for each ratio and speed.

    The spin-up is a kinematic ramp, or, with ``drill_torque_Nm``, integrated under the drive's
    envelope τ = min(τ_cmd, DRIVE_LIMIT_NM·(1 − ω/NO_LOAD_RAD_PER_S)) (logged: ``drive_torque_Nm``
    = τ_cmd; the simulator's drill model, acquisition/sim/physics.py)."""
    t_all, th_f, th_l, phase, run, drive = [], [], [], [], [], []
    t0, angle_f, angle_l = 0.0, 0.0, 0.0
    k = 0
    for r in ratios:
        j = J_IN + r * r * J_LOAD
        for w0 in speeds:
            n_rest = 200
            if drill_torque_Nm is None:
                # rest 0.2 s, spin-up 0.5 s at constant acceleration
                n_up = 500
                tt = np.arange(n_rest + n_up) * DT_S
                a = w0 / (n_up * DT_S)
                up_t = np.clip(tt - n_rest * DT_S, 0, None)
                ang = 0.5 * a * up_t**2
                w_end = w0
            else:
                def up(_t, y, r=r, j=j):
                    tau = min(drill_torque_Nm, DRIVE_LIMIT_NM * max(0.0, 1.0 - y[1] / NO_LOAD_RAD_PER_S))
                    return [y[1], (tau - _friction(y[1], inp) - r * _friction(r * y[1], out)) / j]

                def reached(_t, y, w0=w0):
                    return y[1] - w0

                reached.terminal = True
                sol_up = solve_ivp(up, (0, 30), [0.0, 0.0], method="LSODA", rtol=1e-10, atol=1e-10,
                                   events=reached, dense_output=True, max_step=0.01)
                n_up = int(sol_up.t[-1] / DT_S)
                tt = np.arange(n_rest + n_up) * DT_S
                up_t = np.clip(tt - n_rest * DT_S, 0, None)
                ang = sol_up.sol(up_t)[0]
                w_end = float(sol_up.sol(up_t[-1] + DT_S)[1])
            t_all.append(t0 + tt)
            th_f.append(angle_f + ang)
            th_l.append(angle_l + r * ang)
            phase.append(np.where(tt < n_rest * DT_S, 4, 2))
            run.append(np.full(tt.size, k))
            drive.append(np.where(tt < n_rest * DT_S, 0.0, drill_torque_Nm or 0.0))
            t0 += (n_rest + n_up) * DT_S
            angle_f += float(ang[-1]) + w_end * DT_S
            angle_l += r * (float(ang[-1]) + w_end * DT_S)
            w0 = w_end

            def rhs(_t, y, r=r, j=j):
                return [y[1], -(_friction(y[1], inp) + r * _friction(r * y[1], out)) / j]

            def stopped(_t, y):
                return y[1] - 0.3

            stopped.terminal = True
            sol = solve_ivp(rhs, (0, 60), [0.0, w0], method="LSODA", rtol=1e-10, atol=1e-10,
                            events=stopped, dense_output=True, max_step=0.01)
            tc = np.arange(0, sol.t[-1], DT_S)
            ang = sol.sol(tc)[0]
            t_all.append(t0 + tc)
            th_f.append(angle_f + ang)
            th_l.append(angle_l + r * ang)
            phase.append(np.full(tc.size, 3))
            run.append(np.full(tc.size, k))
            drive.append(np.zeros(tc.size))
            t0 += tc.size * DT_S
            angle_f += float(ang[-1])
            angle_l += r * float(ang[-1])
            k += 1
    t = np.concatenate(t_all)
    f = np.concatenate(th_f)
    lo = np.concatenate(th_l)
    return pd.DataFrame(
        {
            "t_s": np.round(t, 9),
            "flywheel_counts": _counts(f, rng.uniform()),
            "load_counts": _counts(lo, rng.uniform()),
            "motor_counts": np.zeros(t.size, dtype=np.int64),
            "phase_index": np.concatenate(phase),
            "run_index": np.concatenate(run),
            "drive_torque_Nm": np.concatenate(drive),
        }
    )


NO_LOAD_RAD_PER_S = 120.0
DRIVE_LIMIT_NM = 4.0
RIG = {
    "drive_train": {"flywheel_inertia_kg_m2": J_IN, "load_inertia_kg_m2": J_LOAD, "fixed_hemisphere_inertia_kg_m2": 0.0},
    "drive_no_load_speed_rad_per_s": NO_LOAD_RAD_PER_S,
    "drive_torque_limit_Nm": DRIVE_LIMIT_NM,
}
ENCODERS = {"flywheel": (CPR, BITS), "load": (CPR, BITS), "motor": (CPR, BITS)}


def write(tmp_path, name, frame, experiment="spin-down", rig=RIG):
    path = tmp_path / name
    write_dataset(path, frame, experiment=experiment, parameters={}, encoders=ENCODERS, backend="synthetic",
                  rig_parameters=rig)
    return read_dataset(path)


# -- stage 1: the forward model ------------------------------------------------------------


def test_closed_form_matches_numerical_integration():
    """θ(t) of the closed form against solve_ivp of J·ω̇ = −C − V·ω (C = 0.3, V = 0.004, J = 0.0155)."""
    C, V, J = 0.3, 0.004, 0.0155
    sol = solve_ivp(lambda _t, y: [y[1], -(C + V * y[1]) / J], (0, 1.2), [0.5, 36.0], rtol=1e-12, atol=1e-12,
                    dense_output=True)
    t = np.linspace(0, 1.2, 50)
    np.testing.assert_allclose(coast_down_angle_rad(t, 0.5, 36.0, C / J, V / J), sol.sol(t)[0], atol=1e-8)
    # β → 0 limit: θ0 + ω0·t − α·t²/2 exactly
    assert coast_down_angle_rad(3.0, 1.0, 4.0, 0.5, 0.0) == pytest.approx(1.0 + 12.0 - 0.5 * 4.5, abs=1e-12)


# -- stage 2: fits --------------------------------------------------------------------------


def test_fit_coast_down_recovers_rates_from_quantised_angle(rng):
    alpha, beta = 0.3 / J_IN, 0.004 / J_IN
    t = np.arange(0, 1.2, DT_S)
    step = 2 * np.pi / CPR
    theta = np.floor(coast_down_angle_rad(t, 0.0, 36.0, alpha, beta) / step + rng.uniform()) * step
    fit = fit_coast_down(t, theta, inertia_kg_m2=J_IN)
    assert fit.coulomb_decel_rad_per_s2 == pytest.approx(alpha, rel=2e-3)
    assert fit.viscous_rate_per_s == pytest.approx(beta, rel=2e-2)
    assert fit.coulomb_torque_Nm == pytest.approx(0.3, rel=2e-3)
    # residual is the quantisation error: Δ/√12 (Widrow & Kollár), within 20%
    assert fit.residual_rms_rad == pytest.approx(step / math.sqrt(12), rel=0.2)
    assert CoastDownFit.from_dict(fit.to_dict()) == fit
    # reversed direction gives the same rates
    back = fit_coast_down(t, -theta, inertia_kg_m2=J_IN)
    assert back.direction == -1
    assert back.coulomb_decel_rad_per_s2 == pytest.approx(fit.coulomb_decel_rad_per_s2, rel=1e-9)


def test_input_friction_from_zero_ratio_spin_downs(tmp_path, rng):
    ds = write(tmp_path, "sd0", spin_down_frame(rng))
    with pytest.warns(FrictionFitWarning, match="output friction not identified"):
        res = fit_friction([ds])
    assert res.output is None
    assert res.input.coulomb_torque_Nm == pytest.approx(IN["fc"], rel=0.02)
    assert res.input.viscous_Nm_s_per_rad == pytest.approx(IN["fv"], rel=0.02)
    lo, hi = res.input.coulomb_ci95
    assert lo < res.input.coulomb_torque_Nm < hi
    assert len(res.coast_downs) == 3
    assert all(abs(c.ratio) < 1e-3 for c in res.coast_downs)


def test_output_friction_separated_at_several_ratios(tmp_path, rng):
    ds = write(tmp_path, "sd", spin_down_frame(rng, ratios=(0.0, 1.0, -1.5)))
    with warnings.catch_warnings():
        warnings.simplefilter("error", FrictionFitWarning)
        res = fit_friction([ds])
    assert res.input.coulomb_torque_Nm == pytest.approx(IN["fc"], rel=0.02)
    assert res.input.viscous_Nm_s_per_rad == pytest.approx(IN["fv"], rel=0.02)
    assert res.output.coulomb_torque_Nm == pytest.approx(OUT["fc"], rel=0.05)
    assert res.output.viscous_Nm_s_per_rad == pytest.approx(OUT["fv"], rel=0.15)
    ratios = sorted(round(c.ratio, 3) for c in res.coast_downs)
    assert ratios[0] == pytest.approx(-1.5, abs=1e-3) and ratios[-1] == pytest.approx(1.0, abs=1e-3)
    doc = res.to_json_dict()
    for side in ("input", "output"):
        assert set(doc[side]["ci95"]) >= {"coulomb_torque_Nm", "viscous_Nm_s_per_rad"}
        assert doc[side]["coulomb_torque_Nm"] == getattr(res, side).coulomb_torque_Nm
    back = FrictionResult.from_json_dict(doc)
    assert back.input == res.input and back.output == res.output
    assert back.coast_downs == res.coast_downs


def test_one_nonzero_ratio_cannot_separate(tmp_path, rng):
    ds = write(tmp_path, "sd1", spin_down_frame(rng, ratios=(1.0,), speeds=(30.0, 20.0)))
    with pytest.raises(IdentificationError, match="cannot be separated"):
        fit_friction([ds])


def test_missing_rig_parameter_is_named(tmp_path, rng):
    # J_load is needed only for coasts away from ratio zero (J_in + r²·J_load)
    frame = spin_down_frame(rng, ratios=(0.0, 1.0), speeds=(20.0,))
    ds = write(tmp_path, "sdr", frame, rig={"drive_train": {"flywheel_inertia_kg_m2": J_IN}})
    with pytest.raises(DatasetError, match="rig key 'drive_train.load_inertia_kg_m2' missing.*--rig"):
        fit_friction([ds])
    ds0 = write(tmp_path, "sdr0", spin_down_frame(rng, speeds=(20.0,)), rig={"drive_train": {}})
    with pytest.raises(DatasetError, match="rig key 'drive_train.flywheel_inertia_kg_m2' missing"):
        fit_friction([ds0], inertia="rig")
    # without --inertia rig the coasts still give what they identify: F_c/J and F_v/J
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FrictionFitWarning)
        res = fit_friction([ds0])
    assert res.input is None and res.inertia_used.source == "none"
    assert res.input_per_inertia.coulomb_decel_rad_per_s2 > 0
    assert FrictionResult.from_json_dict(res.to_json_dict()).input_per_inertia == res.input_per_inertia


def test_wrong_experiment_is_named(tmp_path, rng):
    ds = write(tmp_path, "st", spin_down_frame(rng, speeds=(20.0,)), experiment="staircase")
    with pytest.raises(DatasetError, match="'staircase'"):
        fit_friction([ds])


# -- reconfiguration sweeps ----------------------------------------------------------------

REC = dict(fc=0.18, fv=2e-4)


def sweep_frame(rng, velocities=(4.0, 8.0, 16.0, 32.0), fc=REC["fc"], fv=REC["fv"], fs=0.0, vs=1.0,
                hi=120.0) -> pd.DataFrame:
    """Motor ramps low→high at +v and back at −v; τ = ±(F_c + F_v·v) + g(θ) + noise, with a
    0.3 s reversal transient (torque still of the old sign) that the fit must skip."""
    lo = 10.0  # rad; positive and below 2**16 counts (with hi), so the counter starts unwrapped
    t_list, th_list, v_list, tq_list = [], [], [], []
    t0 = 0.0
    th = lo

    def g(x):
        return 0.12 * np.sin((x - 60.0) / 25.0) + 0.02

    for v in velocities:
        for sign in (1, -1):
            n = int(round((hi - lo) / v / DT_S))
            k = np.arange(n)
            ang = th + sign * v * k * DT_S
            lag = np.clip(k * DT_S / 0.3, 0, 1)  # torque reverses over 0.3 s after a reversal
            level = fc + fs * math.exp(-((v / vs) ** 2)) + fv * v
            tq = (2 * lag - 1) * sign * level + g(ang) + 0.01 * rng.standard_normal(n)
            t_list.append(t0 + k * DT_S)
            th_list.append(ang)
            v_list.append(np.full(n, sign * v))
            tq_list.append(tq)
            t0 += n * DT_S
            th = float(ang[-1]) + sign * v * DT_S
    th_all = np.concatenate(th_list)
    return pd.DataFrame(
        {
            "t_s": np.round(np.concatenate(t_list), 9),
            "flywheel_counts": np.zeros(th_all.size, dtype=np.int64),
            "load_counts": np.zeros(th_all.size, dtype=np.int64),
            "motor_counts": _counts(th_all, rng.uniform()),
            "motor_torque_Nm": np.concatenate(tq_list),
            "motor_velocity_cmd_rad_per_s": np.concatenate(v_list),
        }
    )


def test_reconfiguration_friction_from_sweeps(tmp_path, rng):
    ds = write(tmp_path, "sw", sweep_frame(rng), experiment="friction-sweep")
    res = fit_friction([ds])
    rec = res.reconfiguration
    assert rec.shaft == "motor"
    assert rec.coulomb_torque_Nm == pytest.approx(REC["fc"], rel=0.02)
    assert rec.viscous_Nm_s_per_rad == pytest.approx(REC["fv"], abs=1e-4)
    assert len(res.sweep_levels) == 4
    # gravity residual recovered at the bins: g(θ) = 0.12·sin((θ − 60)/25) + 0.02
    th = np.array([g[0] for g in res.gravity_residual])
    tq = np.array([g[1] for g in res.gravity_residual])
    np.testing.assert_allclose(tq, 0.12 * np.sin((th - 60.0) / 25.0) + 0.02, atol=0.01)
    assert res.input is None and res.output is None


def test_reconfiguration_stribeck(tmp_path, rng):
    ds = write(tmp_path, "sws", sweep_frame(rng, velocities=(1.5, 2.0, 3.0, 5.0, 8.0, 16.0), fs=0.06, vs=3.0, hi=50.0),
               experiment="friction-sweep")
    rec = fit_friction([ds], stribeck=True).reconfiguration
    assert rec.coulomb_torque_Nm == pytest.approx(REC["fc"], rel=0.03)
    assert rec.stribeck_torque_Nm == pytest.approx(0.06, rel=0.15)
    assert rec.stribeck_velocity_rad_per_s == pytest.approx(3.0, rel=0.15)
    assert rec.torque_Nm(-2.0) == pytest.approx(-rec.torque_Nm(2.0))


def test_stribeck_needs_five_velocities(tmp_path, rng):
    ds = write(tmp_path, "sw", sweep_frame(rng, velocities=(4.0, 16.0)), experiment="friction-sweep")
    with pytest.raises(IdentificationError, match="5 or more"):
        fit_friction([ds], stribeck=True)


# -- identification never reads truth --------------------------------------------------------


def _docstring_nodes(tree: ast.AST) -> set[int]:
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = getattr(node, "body", [])
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                ids.add(id(body[0].value))
    return ids


def test_no_ident_module_reads_truth_columns():
    """Static scan: outside docstrings, no string in ident/ names a ``truth_`` column, and only
    the dataset reader (which defines the prefix to strip it) refers to the prefix at all."""
    root = pathlib.Path(__file__).resolve().parents[1] / "ident"
    offenders = []
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        docs = _docstring_nodes(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
                if "truth_" in node.value:
                    if path.name == "dataset.py" and node.value in ("truth_", "truth_removed"):
                        continue  # TRUTH_PREFIX and the meta flag of Dataset.without_truth()
                    offenders.append(f"{path.name}:{node.lineno}: {node.value[:40]!r}")
            if isinstance(node, (ast.Name, ast.Attribute)):
                name = node.id if isinstance(node, ast.Name) else node.attr
                if name in ("TRUTH_PREFIX", "truth_columns") and path.name != "dataset.py":
                    offenders.append(f"{path.name}:{node.lineno}: uses {name}")
    assert offenders == [], offenders
    assert (root / "friction.py").exists()  # the scan saw the friction module


def test_truth_scan_would_catch_a_reader(tmp_path):
    """The scan's rule fires on code that reads a truth column (so the test above can fail)."""
    src = 'def f(ds):\n    """Reads truth_ratio (docstring: allowed)."""\n    return ds.data["truth_ratio"]\n'
    tree = ast.parse(src)
    docs = _docstring_nodes(tree)
    hits = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
            and id(n) not in docs and "truth_" in n.value]
    assert hits == ["truth_ratio"]


def test_windup_travel_detects_the_knee():
    from dhcvt.ident.friction import windup_travel_rad

    s = np.linspace(0, 60, 6001)
    torque = np.where(s < 12.0, -0.2 + 0.4 * s / 12.0, 0.2 + 0.0005 * (s - 12.0))  # knee at 12 rad
    assert 12.0 <= windup_travel_rad(s, torque) <= 14.0
    assert windup_travel_rad(s, np.full_like(s, 0.2) + 1e-4 * s) < 5.0  # no wind-up: little skipped


def test_narrow_speed_span_warns(tmp_path, rng):
    """A flywheel with almost no friction barely slows in its coast: C and V are collinear."""
    inp = dict(fc=0.0, fv=1e-5, fs=0.0, vs=0.5)
    frame = spin_down_frame(rng, speeds=(30.0,), inp=inp, out=OUT)
    frame = frame[frame["t_s"] < 8.0].reset_index(drop=True)  # a coast cut after ~7 s
    ds = write(tmp_path, "slow", frame)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="spin-downs at one", category=FrictionFitWarning)
        with pytest.warns(FrictionFitWarning, match="nearly collinear"):
            res = fit_friction([ds])
    # the total drag at the mean speed is still right (within 1%)
    w = 29.9
    assert res.input.coulomb_torque_Nm + res.input.viscous_Nm_s_per_rad * w == pytest.approx(1e-5 * w, rel=0.01)


def test_inertia_identified_from_drill_spin_ups(tmp_path, rng):
    """Inverse dynamics on the rig: J_in and J_load from the spin-ups, not from the rig file."""
    ds = write(tmp_path, "sdj", spin_down_frame(rng, ratios=(0.0, 1.0, -1.5), speeds=(30.0, 15.0), drill_torque_Nm=3.0))
    res = fit_friction([ds])
    assert res.inertia is not None and res.inertia.n_spin_ups >= 4  # of 6; the shortest are too short
    assert res.inertia.input_inertia_kg_m2 == pytest.approx(J_IN, rel=0.01)
    assert res.inertia.load_inertia_kg_m2 == pytest.approx(J_LOAD, rel=0.05)
    lo, hi = res.inertia.input_ci95
    assert lo < res.inertia.input_inertia_kg_m2 < hi
    assert FrictionResult.from_json_dict(res.to_json_dict()).inertia == res.inertia


def test_no_inertia_without_drive_torque(tmp_path, rng):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FrictionFitWarning)
        res = fit_friction([write(tmp_path, "sdk", spin_down_frame(rng, speeds=(20.0,)))])
    assert res.inertia is None  # kinematic spin-up: the logged drive torque is 0


def test_coast_fit_warns_when_a_torque_still_acts(rng):
    t = np.arange(0, 1.0, DT_S)
    step = 2 * np.pi / CPR
    # speeding up at 5 rad/s²: α = −5 (a drive still pushing), no viscous
    theta = np.floor(coast_down_angle_rad(t, 0.0, 10.0, -5.0, 0.0) / step + rng.uniform()) * step
    with pytest.warns(FrictionFitWarning, match="negative Coulomb deceleration"):
        fit_coast_down(t, theta)
