"""Logs as real instruments write them: headerless text, CRLF, broken lines, gaps, dropouts.

Two parts. The always-run tests write their own small fixtures, one per quirk of the real
flywheel spin-down logs described in ``../shared/real-logs/README.md`` (CRLF, no header, 9
whitespace-separated columns, a first line cut off, a 5-field line, time gaps, irregular
2–100 ms sampling, single-sample rpm dropouts to 0, a log without a flywheel inertia), from an
independent closed-form coast-down written here:

    J·dω/dt = −F_c·sign(ω) − F_v·ω   ⇒   ω(t) = (ω0 + F_c/F_v)·e^(−F_v·t/J) − F_c/F_v   (ω > 0)

with known F_c, F_v, J to recover. The second part reads the real logs from
``../shared/real-logs/flywheel-spindown/`` (relative to the repository) when that folder exists
and skips otherwise; they are never copied into the repository.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from dhcvt.cli import main
from dhcvt.datasets.dataset import DatasetError, read_dataset
from dhcvt.datasets.log_import import import_log
from dhcvt.ident.coast_down import coast_downs_of_dataset
from dhcvt.ident.segments import find_coasts

REPO = Path(__file__).resolve().parents[1]
MAP = REPO / "datasets" / "examples" / "dev-dyno-spindown-map.toml"
REAL = REPO.parent / "shared" / "real-logs" / "flywheel-spindown"

# The fixture's drive train (an independent model, not the simulator's numbers).
J_KG_M2 = 0.8489
FC_NM = 0.05
FV_NM_S_PER_RAD = 0.0016


def omega_closed_form(t_s: np.ndarray, omega0: float, fc: float = FC_NM, fv: float = FV_NM_S_PER_RAD,
                      j: float = J_KG_M2) -> np.ndarray:
    """ω(t) = (ω0 + F_c/F_v)·e^(−F_v·t/J) − F_c/F_v (module docstring), clipped at 0 (it stops)."""
    w = (omega0 + fc / fv) * np.exp(-fv * t_s / j) - fc / fv
    return np.maximum(w, 0.0)


def irregular_times_s(rng: np.random.Generator, duration_s: float, lo_s: float = 0.002,
                      hi_s: float = 0.1) -> np.ndarray:
    """Sample times with steps drawn uniformly in [lo_s, hi_s] (a logger whose rate drifts)."""
    steps = rng.uniform(lo_s, hi_s, int(2 * duration_s / lo_s))
    t = np.concatenate(([0.0], np.cumsum(steps)))
    return t[t <= duration_s]


def dyno_lines(t_s: np.ndarray, omega: np.ndarray, *, t0_ms: float = 193917.0) -> list[str]:
    """The 9 columns of the dyno logs: V, A, W, rpm, 4.00, time ms, 0, ½Jω², energy."""
    rpm = omega * 60.0 / (2.0 * math.pi)
    lines = []
    for t, r, w in zip(t_s, rpm, omega, strict=True):
        lines.append(f"12.05 0.00 0.01 {r:.2f} 4.00 {t0_ms + 1000.0 * t:.0f} 0.00 {0.5 * J_KG_M2 * w * w:.2f} 2.61")
    return lines


def write_log(path: Path, lines: list[str], *, crlf: bool) -> Path:
    path.write_bytes(("\r\n" if crlf else "\n").join(lines).encode() + (b"\r\n" if crlf else b"\n"))
    return path


def rig_file(tmp_path: Path, inertia_kg_m2: float | None = J_KG_M2) -> Path:
    path = tmp_path / "rig.toml"
    path.write_text("" if inertia_kg_m2 is None else f"[drive_train]\nflywheel_inertia_kg_m2 = {inertia_kg_m2!r}\n")
    return path


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20190528)


def _coast(rng: np.random.Generator, duration_s: float = 60.0, omega0: float = 45.0, *,
           lo_s: float = 0.002, hi_s: float = 0.1, noise: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    t = irregular_times_s(rng, duration_s, lo_s, hi_s)
    w = omega_closed_form(t, omega0)
    return t, w + noise * rng.standard_normal(t.size)


# --------------------------------------------------------------------------------------------
# Always-run: one fixture per quirk
# --------------------------------------------------------------------------------------------


def test_headerless_crlf_9_columns_with_cut_first_line_and_5_field_line(tmp_path, rng, capsys):
    t, w = _coast(rng, 20.0)
    lines = dyno_lines(t, w)
    lines[0] = lines[0][len("12.05 0.00 0.01"):].strip()  # first line cut at its start: 6 fields
    lines[10] = " ".join(lines[10].split()[:5])  # a 5-field line (line 11)
    log = write_log(tmp_path / "spindown.txt", lines, crlf=True)
    meta = import_log(log, MAP, tmp_path / "ds")
    skipped = meta["import"]["skipped_lines"]
    assert skipped["count"] == 2
    assert [x["line"] for x in skipped["lines"]] == [1, 11]
    assert "5 fields; expected 9" in skipped["lines"][1]["reason"]
    ds = read_dataset(tmp_path / "ds")
    assert len(ds.data) == t.size - 2 and list(ds.data.columns) == [
        "t_s", "flywheel_velocity_rad_per_s", "bus_voltage_V", "motor_current_A", "run_index"]
    # rpm → rad/s, ms → s, shifted to start at zero (the first kept line is line 2)
    assert ds.data["t_s"].iloc[0] == 0.0
    np.testing.assert_allclose(ds.data["flywheel_velocity_rad_per_s"].to_numpy(), np.delete(w, [0, 10]),
                               atol=0.01 * 2 * math.pi / 60)
    with pytest.raises(DatasetError, match=r"2 malformed line\(s\) \(line 1: 6 fields; expected 9; line 11"):
        import_log(log, MAP, tmp_path / "strict", strict=True)
    # `dhcvt datasets show` says what the import skipped, by line number
    from dhcvt.cli import main

    capsys.readouterr()
    assert main(["datasets", "show", str(tmp_path / "ds")]) == 0
    shown = capsys.readouterr().out
    assert "skipped      2 (skipped lines: 1, 11)" in shown
    assert "encoders     none (the log carries no encoder counts)" in shown


def test_lf_and_crlf_give_the_same_dataset(tmp_path, rng):
    t, w = _coast(rng, 5.0)
    lines = dyno_lines(t, w)
    a = import_log(write_log(tmp_path / "lf.txt", lines, crlf=False), MAP, tmp_path / "lf")
    b = import_log(write_log(tmp_path / "crlf.txt", lines, crlf=True), MAP, tmp_path / "crlf")
    assert a["data_sha256"] == b["data_sha256"]


def test_irregular_sampling_coast_recovers_friction(tmp_path, rng):
    """2–100 ms steps, rpm with 2 decimals and noise: F_c, F_v within 2 % of the closed form's."""
    t, w = _coast(rng, 400.0, noise=0.02)
    log = write_log(tmp_path / "irregular.txt", dyno_lines(t, w), crlf=True)
    import_log(log, MAP, tmp_path / "ds", rig=rig_file(tmp_path))
    out = tmp_path / "f.json"
    assert main(["fit", "friction", str(tmp_path / "ds"), "--no-figures", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["input"]["coulomb_torque_Nm"] == pytest.approx(FC_NM, rel=0.02)
    assert doc["input"]["viscous_Nm_s_per_rad"] == pytest.approx(FV_NM_S_PER_RAD, rel=0.02)
    assert doc["inertia_used"]["source"] == "rig"
    (coast,) = doc["coast_downs"]
    # the measured deceleration is the slope of a noisy speed: its noise is most of the residual
    assert coast["measured"] == "speed" and coast["deceleration_rms_fraction"] < 0.1


def test_rpm_dropouts_to_zero_are_left_out(tmp_path, rng):
    t, w = _coast(rng, 300.0, lo_s=0.01, hi_s=0.03)
    drop = np.sort(rng.choice(np.arange(5, t.size - 5), size=t.size // 10, replace=False))
    drop = drop[np.diff(np.concatenate(([-9], np.sort(drop)))) > 2]  # single-sample dropouts
    w_logged = w.copy()
    w_logged[drop] = 0.0
    log = write_log(tmp_path / "dropouts.txt", dyno_lines(t, w_logged), crlf=False)
    import_log(log, MAP, tmp_path / "ds", rig=rig_file(tmp_path))
    ds = read_dataset(tmp_path / "ds")
    coasts = find_coasts(ds)
    assert len(coasts) == 1  # the dropouts neither end the coast nor start a new one
    (fit,) = coast_downs_of_dataset(ds)
    assert fit.n_samples < coasts[0].stop - coasts[0].start  # dropouts are not fitted
    assert fit.coulomb_torque_Nm == pytest.approx(FC_NM, rel=0.02)
    assert fit.viscous_Nm_s_per_rad == pytest.approx(FV_NM_S_PER_RAD, rel=0.02)


def test_a_held_hall_reading_at_the_end_is_not_fitted(tmp_path, rng):
    """A hall sensor that times out holds its last rpm while the flywheel keeps slowing."""
    t, w = _coast(rng, 200.0, lo_s=0.02, hi_s=0.02)
    held = t > 150.0
    w_logged = np.where(held, w[np.argmax(held)], w)
    log = write_log(tmp_path / "held.txt", dyno_lines(t, w_logged), crlf=False)
    import_log(log, MAP, tmp_path / "ds", rig=rig_file(tmp_path))
    (fit,) = coast_downs_of_dataset(read_dataset(tmp_path / "ds"))
    assert fit.coulomb_torque_Nm == pytest.approx(FC_NM, rel=0.02)
    assert fit.viscous_Nm_s_per_rad == pytest.approx(FV_NM_S_PER_RAD, rel=0.02)
    assert fit.deceleration_rms_fraction < 0.05


def test_time_gap_splits_the_log_into_runs_no_coast_crosses(tmp_path, rng, capsys):
    """Two coasts, the logger stalled 600 s between them (dropped, as in the real logs)."""
    t1, w1 = _coast(rng, 50.0, 40.0, lo_s=0.01, hi_s=0.01)
    t2, w2 = _coast(rng, 50.0, 30.0, lo_s=0.01, hi_s=0.01)
    t = np.concatenate((t1, t1[-1] + 600.0 + t2))
    w = np.concatenate((w1, w2))
    log = write_log(tmp_path / "gap.txt", dyno_lines(t, w), crlf=True)
    meta = import_log(log, MAP, tmp_path / "ds", rig=rig_file(tmp_path))
    assert [g["gap_s"] for g in meta["import"]["time_gaps"]] == [pytest.approx(600.0, abs=0.01)]
    assert [r["n_rows"] for r in meta["import"]["runs"]] == [t1.size, t2.size]
    ds = read_dataset(tmp_path / "ds")
    coasts = find_coasts(ds)
    assert len(coasts) == 2
    runs = ds.data["run_index"].to_numpy()
    for c in coasts:
        assert runs[c.start] == runs[c.stop - 1]
    from dhcvt.cli import main

    capsys.readouterr()
    assert main(["datasets", "show", str(tmp_path / "ds")]) == 0
    shown = capsys.readouterr().out
    assert "time gaps    600 s after" in shown and f"({t1.size} rows), 1: " in shown


def test_a_speed_that_jumps_across_a_gap_is_not_one_coast(tmp_path, rng):
    # Without the map's max_gap_s the two coasts would join across the gap: with it they do not.
    t1, w1 = _coast(rng, 30.0, 40.0, lo_s=0.01, hi_s=0.01)
    t = np.concatenate((t1, t1[-1] + 100.0 + t1))
    w = np.concatenate((w1, w1 - 5.0))
    log = write_log(tmp_path / "gap.txt", dyno_lines(t, w), crlf=False)
    no_gap = tmp_path / "no-gap.toml"
    no_gap.write_text(MAP.read_text().replace("max_gap_s = 1.0", ""))
    import_log(log, no_gap, tmp_path / "joined")
    import_log(log, MAP, tmp_path / "split")
    assert len(find_coasts(read_dataset(tmp_path / "joined"))) == 1
    assert len(find_coasts(read_dataset(tmp_path / "split"))) == 2


def test_no_flywheel_inertia_gives_rates_and_says_so(tmp_path, rng, capsys):
    t, w = _coast(rng, 300.0, lo_s=0.02, hi_s=0.02)
    log = write_log(tmp_path / "hub.txt", dyno_lines(t, w), crlf=False)
    import_log(log, MAP, tmp_path / "ds")
    out = tmp_path / "f.json"
    assert main(["fit", "friction", str(tmp_path / "ds"), "--no-figures", "--out", str(out)]) == 0
    assert "F_c/J" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert doc["input"] is None and doc["inertia_used"]["source"] == "none"
    rates = doc["input_per_inertia"]
    assert rates["coulomb_decel_rad_per_s2"] == pytest.approx(FC_NM / J_KG_M2, rel=0.02)
    assert rates["viscous_rate_per_s"] == pytest.approx(FV_NM_S_PER_RAD / J_KG_M2, rel=0.02)
    assert "F_c/J" in rates["note"]


def test_inertia_identified_from_a_speed_channel_and_a_current(tmp_path, rng):
    """A spin-up by a known torque (logged as a motor current, torque constant in the map), then a
    coast; the rig file's inertia is 20 % off. Closed form of the spin-up at constant torque τ:
    ω(t) = ω∞ + (ω0 − ω∞)·e^(−F_v·t/J), ω∞ = (τ − F_c)/F_v."""
    kt_nm_per_a, tau_nm = 0.25, 0.5
    t_up = irregular_times_s(rng, 60.0, 0.005, 0.03)
    w_inf = (tau_nm - FC_NM) / FV_NM_S_PER_RAD
    w_up = w_inf + (1.0 - w_inf) * np.exp(-FV_NM_S_PER_RAD * t_up / J_KG_M2)
    t_down = irregular_times_s(rng, 300.0, 0.005, 0.03)[1:]
    w_down = omega_closed_form(t_down, float(w_up[-1]))
    t = np.concatenate((t_up, t_up[-1] + t_down))
    w = np.concatenate((w_up, w_down)) + 0.02 * rng.standard_normal(t.size)
    lines = dyno_lines(t, w)
    current = np.where(t <= t_up[-1], tau_nm / kt_nm_per_a, 0.0)
    lines = [f"{ln.split()[0]} {a:.2f} " + " ".join(ln.split()[2:]) for ln, a in zip(lines, current, strict=True)]
    log = write_log(tmp_path / "spin-up.txt", lines, crlf=True)
    mapping = tmp_path / "map.toml"
    mapping.write_text(MAP.read_text() + f'\n[columns.drive_torque_Nm]\nsource = "motor_current"\nscale = {kt_nm_per_a}\n')
    import_log(log, mapping, tmp_path / "ds", rig=rig_file(tmp_path, 1.2 * J_KG_M2))
    out = tmp_path / "f.json"
    assert main(["fit", "friction", str(tmp_path / "ds"), "--no-figures", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    used = doc["inertia_used"]
    assert used["source"] == "identified"
    assert used["rig_input_inertia_kg_m2"] == pytest.approx(1.2 * J_KG_M2)
    assert used["input_inertia_kg_m2"] == pytest.approx(J_KG_M2, rel=0.02)
    assert doc["input"]["coulomb_torque_Nm"] == pytest.approx(FC_NM, rel=0.02)
    assert doc["input"]["viscous_Nm_s_per_rad"] == pytest.approx(FV_NM_S_PER_RAD, rel=0.02)


def test_backward_and_repeated_time_stamps_as_the_map_says(tmp_path, rng):
    t, w = _coast(rng, 2.0, lo_s=0.01, hi_s=0.01)
    lines = dyno_lines(t, w)
    lines.insert(50, lines[40])  # a stamp from the past (a logger's buffer replayed)
    log = write_log(tmp_path / "back.txt", lines, crlf=False)
    with pytest.raises(DatasetError, match=r"'time_ms' goes back at line 51.*backward_times = 'drop'"):
        import_log(log, MAP, tmp_path / "a")
    drop = tmp_path / "drop.toml"
    drop.write_text(MAP.read_text().replace('time_unit = "ms"', 'time_unit = "ms"\nbackward_times = "drop"'))
    meta = import_log(log, drop, tmp_path / "b")
    assert meta["n_rows"] == t.size
    assert meta["import"]["dropped_rows"]["lines"][0]["line"] == 51


def test_independent_closed_form_matches_the_fit_model():
    """The test's ω(t) and the library's coast-down model agree (α = F_c/J, β = F_v/J)."""
    from dhcvt.ident.friction_result import CoastDownFit

    t = np.linspace(0.0, 100.0, 101)
    fit = CoastDownFit(FC_NM / J_KG_M2, FV_NM_S_PER_RAD / J_KG_M2, ((0.0, 0.0), (0.0, 0.0)), 45.0, 0.0, 0.0,
                       0.0, 100.0, 101, 0.0)
    np.testing.assert_allclose(fit.speed_rad_per_s(t), omega_closed_form(t, 45.0), rtol=1e-12)


# --------------------------------------------------------------------------------------------
# The real logs (skipped without ../shared/real-logs/)
# --------------------------------------------------------------------------------------------

REAL_LOGS = {
    # name: (rig inertia or None, coasts expected)
    "spindown_noRotor_2.txt": (J_KG_M2, 1),
    "spindown_noRotor_4.txt": (J_KG_M2, 1),
    "spindown_noRotor_may28_after_flippedDir.txt": (J_KG_M2, 1),
    "dynoHubSprocket_indyno_connected.txt": (None, 1),
}


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:coast-down fit .* viscous rate at its bound 0")  # the hub log: see below
@pytest.mark.skipif(not REAL.is_dir(), reason="../shared/real-logs/flywheel-spindown/ not present")
@pytest.mark.parametrize("name", sorted(REAL_LOGS))
def test_real_log_imports_and_fits(name, tmp_path):
    inertia, n_coasts = REAL_LOGS[name]
    meta = import_log(REAL / name, MAP, tmp_path / "ds", rig=rig_file(tmp_path, inertia))
    assert meta["n_rows"] > 800
    ds = read_dataset(tmp_path / "ds")
    coasts = find_coasts(ds)
    assert len(coasts) == n_coasts
    fits = coast_downs_of_dataset(ds)
    assert len(fits) == n_coasts and all(f.speed_start_rad_per_s > 2.0 for f in fits)
    if inertia is None:  # the hub's deceleration rises as it slows: F_v/J sits at 0, the fit warns
        assert all(f.inertia_kg_m2 is None for f in fits)
        assert all(f.coulomb_decel_rad_per_s2 > 0 and f.deceleration_rms_fraction < 0.25 for f in fits)
    else:
        for f in fits:  # the fitted torque reproduces the measured deceleration over the coast
            assert f.coulomb_torque_Nm > 0 and f.viscous_Nm_s_per_rad > 0
            assert f.deceleration_rms_fraction < 0.1


# --------------------------------------------------------------------------------------------
# Inertia from data: a simulated rig whose rig file's inertias are 20 % off
# --------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_identified_inertia_recovers_friction_with_a_rig_file_20_percent_off(tmp_path):
    """Truth from the simulator's rig TOML; the fit sees only the dataset and the wrong rig file."""
    import tomllib

    truth = tomllib.loads((REPO / "acquisition" / "rigs" / "as-built.toml").read_text())
    dt = truth["drive_train"]
    assert main(["acquire", "spin-down", "--backend", "sim", "--rig", "as-built", "--seed", "3",
                 "--out", str(tmp_path / "sd")]) == 0
    wrong = tmp_path / "rig.toml"
    wrong.write_text(
        f"drive_torque_limit_Nm = {truth['drive_torque_limit_Nm']!r}\n"
        f"drive_no_load_speed_rad_per_s = {truth['drive_no_load_speed_rad_per_s']!r}\n[drive_train]\n"
        + "".join(f"{k} = {1.2 * dt[k]!r}\n" for k in ("flywheel_inertia_kg_m2", "load_inertia_kg_m2",
                                                        "fixed_hemisphere_inertia_kg_m2")))
    fc, fv = truth["input_friction"]["coulomb_torque_Nm"], truth["input_friction"]["viscous_Nm_s_per_rad"]
    docs = {}
    for mode in ("identified", "rig"):
        out = tmp_path / f"{mode}.json"
        assert main(["fit", "friction", str(tmp_path / "sd"), "--rig", str(wrong), "--inertia", mode,
                     "--no-figures", "--out", str(out)]) == 0
        docs[mode] = json.loads(out.read_text())
    ident = docs["identified"]
    assert ident["inertia_used"]["source"] == "identified"
    assert ident["inertia_used"]["rig_input_inertia_kg_m2"] == pytest.approx(1.2 * dt["flywheel_inertia_kg_m2"])
    assert ident["input"]["coulomb_torque_Nm"] == pytest.approx(fc, rel=0.02)
    assert ident["input"]["viscous_Nm_s_per_rad"] == pytest.approx(fv, rel=0.02)
    # the rig's inertia scales the same rates 20 % too high: the test could fail
    assert docs["rig"]["input"]["coulomb_torque_Nm"] == pytest.approx(1.2 * fc, rel=0.02)
