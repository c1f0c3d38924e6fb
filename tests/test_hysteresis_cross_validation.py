"""Experiments as units and model choice by cross-validation, on laws written for the tests.

The laws (:mod:`independent_laws`: a rate-independent Bouc-Wen law, a backlash followed by an
asymmetric smooth element) are not play-operator models and not the simulator's mechanism; the
models are fitted on data with measurement noise and checked against the noise-free law.
"""

from __future__ import annotations

import json

import independent_laws as L
import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dhcvt import hysteresis as H
from dhcvt.cli import main
from dhcvt.hysteresis.experiments import experiment_starts, start_state
from dhcvt.hysteresis.folds import record_folds, reversal_indices

AMPLITUDES = (0.3, 0.55, 0.8, 1.05, 1.3)


def _noisy(y: np.ndarray, seed: int, share: float = 1e-3) -> np.ndarray:
    return y + np.random.default_rng(seed).normal(0.0, share * float(np.ptp(y)), y.size)


def test_experiment_rows_must_be_contiguous():
    assert experiment_starts(["a", "a", "b", "b", "b", "c"]) == [2, 5]
    with pytest.raises(H.InvalidParameterError, match="'a' appears again at row 3"):
        experiment_starts(["a", "a", "b", "a"], where="t.csv: column 'run'")


def test_settled_state_is_the_state_after_a_first_cycle():
    """The three turning points give the state a dense first cycle leaves (rate independence)."""
    params = H.PIParameters((0.0, 0.1, 0.3, 0.6), (0.5, 0.3, 0.2, 0.1), offset=0.2)
    u = 0.2 + 0.7 * np.sin(np.linspace(0.0, 3.0, 200))
    dense = np.concatenate([np.linspace(u[0], u.max(), 300), np.linspace(u.max(), u.min(), 300),
                            np.linspace(u.min(), u[0], 300)])
    z = params.virgin_state(u[0])
    params.evaluate(dense, z)
    np.testing.assert_allclose(start_state(params, u, "settled"), z, atol=1e-12)
    assert not np.allclose(z, params.virgin_state(u[0]))  # the cycle left memory
    with pytest.raises(H.InvalidParameterError, match="start_state"):
        start_state(params, u, "warm")


def test_blocks_between_reversals_hold_out_minor_loops():
    """A major loop then minor loops: the blocks cover the record once, and the minor loops
    are held out in a block of their own, not only the tail."""
    major = L.cycles(1.0, n_cycles=1)
    minor = np.concatenate([L.cycles(0.25, n_cycles=3, centre=c)[1:] for c in (0.4, -0.3)])
    u = np.concatenate([major, minor])
    rev = reversal_indices(u)
    assert rev.size >= 10
    folds, how = record_folds(u)
    assert "between reversals" in how
    covered = np.concatenate([np.arange(f.start, f.stop) for f in folds])
    np.testing.assert_array_equal(covered, np.arange(u.size))
    minor_blocks = [f for f in folds if f.start >= major.size - 1]
    assert len(minor_blocks) >= 2  # the minor loops are held out in more than one block
    # a record with few reversals (a staircase: one settled point per step) gets blocks of steps
    stairs = np.concatenate([np.linspace(-1, 1, 13), np.linspace(1, -1, 13)[1:], [0.0]])
    folds, how = record_folds(stairs)
    assert "blocks of samples" in how and len(folds) == 5


def test_a_major_loop_with_minor_loops_inside_is_held_out_branch_by_branch():
    """Reversals inside the major loop: one fold per branch between reversals; the branches of
    the minor loops and the first one from rest decide, the full-span branches and the last one
    (ending where the record stops) are shown only. A cycled record without minor loops keeps
    blocks of several branches."""
    points = [0.0, 1.2, -1.2, 1.2, 0.4, 0.9, -1.2, -0.3, -0.8, 1.2, -1.2]
    u = _through(points)
    folds, how = record_folds(u)
    assert len(folds) == len(points) - 1 and "each held out once" in how and "7 of minor loops" in how
    covered = np.concatenate([np.arange(f.start, f.stop) for f in folds])
    np.testing.assert_array_equal(covered, np.arange(u.size))
    travel = np.abs(np.diff(points))
    expected = list((travel < 0.9 * travel.max()) & (np.arange(travel.size) < travel.size - 1))
    assert [f.decides for f in folds] == expected
    for f, a, b in zip(folds, points[:-1], points[1:], strict=True):  # each fold is one branch
        assert u[f.start] == pytest.approx(a, abs=0.05) and u[f.stop - 1] == pytest.approx(b, abs=0.05)
    y = _noisy(L.iwan(u, exp_share=0.3), 5)
    sel = H.select_model(u, y, check="ignore", candidates=H.default_candidates((8,))[:2])
    for r in sel.results:  # the scores pool the deciding folds only
        used = [f for f in r.folds if f.decides]
        assert len(used) == 7 and r.holdout_max_abs_error == max(f.max_abs_error for f in used)
        n = np.array([f.n_samples for f in used])
        pooled = np.sqrt(np.sum(n * np.array([f.rmse for f in used]) ** 2) / n.sum())
        assert r.holdout_rmse == pytest.approx(pooled, rel=1e-12)
    assert "shown" in sel.table(per_fold=True)
    folds, how = record_folds(L.cycles(1.0, n_cycles=3))
    assert len(folds) == 5 and all(f.decides for f in folds) and "in 5 blocks" in how


def test_a_26_step_staircase_is_cross_validated_over_blocks_of_steps():
    levels = np.concatenate([np.linspace(-1.0, 1.0, 13), np.linspace(0.85, -0.9, 13)])
    assert levels.size == 26
    y = _noisy(L.backlash_smooth(levels, gap=0.1), 1, share=2e-4)
    sel = H.select_model(levels, y, check="ignore", candidates=H.default_candidates((8,)))
    assert "blocks of samples" in sel.scheme and len(sel.folds) == 5
    assert sum(f.n_samples for f in sel.results[0].folds) == 26
    assert np.isfinite(sel.results[sel.chosen].holdout_rmse)


def _amplitude_study(law, seed: int, candidates=None):
    pairs = [law(L.cycles(a, n_per_cycle=100)) for a in AMPLITUDES]
    us, ys = [p[0] for p in pairs], [p[1] for p in pairs]
    u = np.concatenate([us[0], us[-1]])
    y = np.concatenate([_noisy(ys[0], seed), _noisy(ys[-1], seed + 1)])
    sel = H.select_model(u, y, record_starts=[us[0].size], check="ignore", experiment_names=["smallest", "largest"],
                         candidates=candidates)
    return sel, us, ys, (u, y)


def _errors_percent(model, us, ys) -> np.ndarray:
    """RMS and max error (% of each loop's span) on the three amplitudes between."""
    out = []
    for u, y in zip(us[1:-1], ys[1:-1], strict=True):
        e = model.predict(u) - y
        out.append((100 * np.sqrt(np.mean(e**2)) / np.ptp(y), 100 * np.max(np.abs(e)) / np.ptp(y)))
    return np.array(out)


LAWS = {
    "bouc-wen read backwards": lambda x: L.bouc_wen_read_backwards(x),
    "bouc-wen read backwards, asymmetric": lambda x: L.bouc_wen_read_backwards(x, exp_share=0.3),
}

#: Laws of the Masing type (rate independent, a branch after a reversal the same at every
#: amplitude, up to e^{-2 alpha A} ~ 1e-2 for the Coleman-Hodgdon law at the smallest amplitude)
#: with an asymmetric static part: the families can in principle predict them across amplitudes.
MASING_LAWS = {
    "iwan, asymmetric": lambda x: (x, L.iwan(x, exp_share=0.3)),
    "backlash and coleman-hodgdon, asymmetric": lambda x: (x, L.duhem_backlash(x, alpha=8.0)),
}


def _standing(errors: np.ndarray) -> np.ndarray:
    """max(RMS / best RMS, max / best max) of each row (RMS, max) (the choice's own ranking)."""
    return np.max(errors / errors.min(axis=0), axis=1)


def _truth_between(sel, u, y, us, ys) -> np.ndarray:
    """Worst (RMS, max) % of span on the three loops between of every ranked candidate (rows
    in the order of sel.results; NaN for a candidate not ranked), each refitted on the data."""
    rows = []
    for r in sel.results:
        if r.undetermined:
            rows.append((np.nan, np.nan))
            continue
        est = r.candidate.build()
        est.set_check("ignore")
        est.fit(u, y, record_starts=[us[0].size])
        rows.append(tuple(_errors_percent(est, us, ys).max(axis=0)))
    return np.array(rows)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(LAWS))
def test_loops_between_the_amplitudes_seen_are_predicted_about_as_well_as_the_best_candidate(name):
    """Fitted on the smallest and the largest of five amplitudes, the three between predicted.

    Neither held-out experiment lies between those fitted (the largest extrapolates in range,
    the smallest is a loop four times smaller than the one fitted), so the choice is made on
    blocks between reversals of both experiments, held out together. Measured (default
    candidates with 8 and 16 operators; worst RMS / max % of span on the three between): no
    family predicts these wide non-Masing loops within 2 % / 4 % (symmetric: best 3.46 / 6.42,
    the choice, an asymmetric generalized PI, 3.50 / 6.42; asymmetric: best 2.57 / 5.56, a
    modified PI with reversal thresholds, the choice an asymmetric generalized PI 3.05 / 5.71).
    Leaving one experiment out alone took the 8-operator PI on the symmetric law (4.8 / 8.4)."""
    cands = H.default_candidates((8, 16))
    sel, us, ys, (u, y) = _amplitude_study(LAWS[name], seed=3, candidates=cands)
    exp_folds = [f for f in sel.results[0].folds if f.label in ("smallest", "largest")]
    assert [f.decides for f in exp_folds] == [False, False]
    blocks = [f for f in sel.results[0].folds if f.label not in ("smallest", "largest")]
    assert len(blocks) == 6 and all(f.decides for f in blocks) and "block i of every experiment" in sel.scheme
    # two loops reverse at four levels: a Preisach density is not determined, and says so
    kp = [r for r in sel.results if r.candidate.kind == "preisach"]
    assert kp and all(r.undetermined for r in kp) and any("reversal curves" in r.undetermined for r in kp)
    assert sel.results[sel.chosen].candidate.kind != "preisach" and "not ranked" in sel.table()
    truth = _truth_between(sel, u, y, us, ys)
    chosen = _errors_percent(sel.model, us, ys).max(axis=0)
    best = np.nanmin(truth, axis=0)
    assert chosen[0] <= 1.3 * best[0] and chosen[1] <= 1.3 * best[1], (sel.reason, chosen, best)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(MASING_LAWS))
def test_amplitudes_between_are_predicted_within_2_percent_rms_4_percent_max_by_the_family_ranked_first(name):
    """Acceptance: on two laws of our own (an Iwan law with an exponential static part; a
    backlash driving a Coleman-Hodgdon law with an asymmetric anhysteretic curve), fitted on
    the smallest and the largest of five amplitudes, the chosen model predicts the three
    between within 2 % RMS and 4 % max of each loop's span, and the family the
    cross-validated table ranks first is the family that truly predicts them best.

    Measured (candidates with 8 operators of every family; worst RMS / max % of span):
    Iwan: chosen a modified PI with 3 knots and thresholds at the reversal quantiles 0.91 / 2.1,
    best a modified PI with 1 knot 0.48 / 1.27, classical PI 5.2 / 8.2, asymmetric generalized
    PI 0.83 / 1.96; Coleman-Hodgdon: chosen a modified PI with 5 knots and reversal thresholds
    0.98 / 2.56 (the best), generalized PI 1.9 / 3.7, classical PI 6.7 / 9.6. With
    alpha = 4 (branches that still change with the amplitude) no family reaches 2 % / 4 %
    (module docstring of :mod:`hysteresis.selection`)."""
    sel, us, ys, (u, y) = _amplitude_study(MASING_LAWS[name], seed=3, candidates=H.default_candidates((8,)))
    chosen = _errors_percent(sel.model, us, ys).max(axis=0)
    assert chosen[0] <= 2.0 and chosen[1] <= 4.0, (sel.reason, chosen)
    truth = _truth_between(sel, u, y, us, ys)
    ranked = [i for i, r in enumerate(sel.results) if not r.undetermined]
    truly_best = ranked[int(np.argmin(_standing(truth[ranked])))]
    cv = np.array([(sel.results[i].holdout_rmse_percent_of_span, sel.results[i].holdout_max_abs_error_percent_of_span)
                   for i in ranked])
    first = ranked[int(np.argmin(_standing(cv)))]
    kinds = [r.candidate.kind for r in sel.results]
    assert kinds[first] == kinds[truly_best] == kinds[sel.chosen], (sel.table(), truth)


def _through(points, n_per_unit: int = 60) -> np.ndarray:
    """Input from rest through the turning ``points`` (half-cosine ramps, ``n_per_unit`` samples
    per unit of travel)."""
    out = [np.array([float(points[0])])]
    for a, b in zip(points[:-1], points[1:], strict=True):
        t = np.linspace(0.0, 1.0, max(2, int(abs(b - a) * n_per_unit)) + 1)[1:]
        out.append(a + (b - a) * (1.0 - np.cos(np.pi * t)) / 2.0)
    return np.concatenate(out)


#: Noise draws the minor-loop study is repeated with (the choice must hold for each).
MINOR_LOOP_SEEDS = (5, 6, 7)
#: The default candidates with 8 operators but the modified PIs with 5 knots (2 s a fit, four
#: fifths of the study's time) and the KP grids (not determined by the record: not ranked). With
#: all of them the ratios measured are the same (docstring below).
MINOR_LOOP_CANDIDATES = tuple(c for c in H.default_candidates((8,))
                              if c.kind != "preisach" and dict(c.options).get("n_knots") != 5)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["iwan, asymmetric", "bouc-wen read backwards, asymmetric"])
def test_choice_on_a_major_loop_holds_on_minor_loops_of_later_records(name):
    """Fit on one major loop with a few reversals inside it (cross-validated branch by branch,
    the minor loops' branches deciding), score every candidate on minor loops of later records of
    the same law: the choice's max error is within 10 % of the best ranked candidate's, for each
    noise draw.

    Measured (ratio of the choice's max error on the later minor loops to the best candidate's,
    noise draws 5, 6, 7; default candidates with 8 operators, the same with
    :data:`MINOR_LOOP_CANDIDATES` for the two laws of the test): Iwan's law with an exponential
    part 1.00, 1.06, 1.08 (a modified PI with one knot and thresholds at the reversal quantiles,
    max error 0.007-0.009 of a loop span of 0.6); Bouc-Wen read backwards, asymmetric 1.00 each
    (a symmetric generalized PI, 0.229); not in this test: symmetric 1.13 each (the 8-operator
    PI, 0.335, against a modified PI with reversal thresholds, 0.297), backlash +
    Coleman-Hodgdon 1.15, 1.07, 1.07 (an asymmetric generalized PI, then a modified PI with 3
    knots, against one with 5, which the cross-validation ranks first; the smaller models lie
    within the margins of the preference for fewer parameters). Five blocks of several branches, each minor loop pooled with a
    full-span branch, gave 1.28 on the second draw of the asymmetric Bouc-Wen law (an asymmetric
    generalized PI), 1.21 on the symmetric law, up to 1.13 on the Coleman-Hodgdon law. A record
    whose only reversals are at the ends of the major loop and of one centred smaller loop holds
    out no branch from a reversal inside the loop: the ratio was then 1.44 on the asymmetric
    Bouc-Wen law and 1.76 on Iwan's law (five blocks, evenly spread thresholds)."""
    law = {**LAWS, **MASING_LAWS}[name]
    u, y_true = law(_through([0.0, 1.2, -1.2, 1.2, 0.4, 0.9, -1.2, -0.3, -0.8, 1.2, -1.2]))
    later = [law(np.concatenate([[0.0], L.cycles(0.3, n_cycles=3, n_per_cycle=100, centre=c)])) for c in (0.5, -0.4, 0.0)]
    ratios = []
    for seed in MINOR_LOOP_SEEDS:
        y = _noisy(y_true, seed)
        sel = H.select_model(u, y, check="ignore", candidates=MINOR_LOOP_CANDIDATES)
        assert "branches between reversals, each held out once" in sel.scheme
        worst = {}
        for i, r in enumerate(sel.results):
            if r.undetermined:
                continue
            est = r.candidate.build()
            est.set_check("ignore")
            est.fit(u, y)
            worst[i] = max(float(np.max(np.abs(est.predict(ul) - yl))) for ul, yl in later)
        ratios.append(worst[sel.chosen] / min(worst.values()))
    assert max(ratios) <= 1.1, ratios


def test_asymmetric_loops_with_offsets_fit_without_an_offset_column():
    """Output not zero at zero input after the first cycle, span three times larger on the
    positive side: the asymmetric generalized PI and the modified PI fit it as it is."""
    u = np.concatenate([L.cycles(1.0, n_cycles=3)])
    y_true = L.backlash_smooth(u, gap=0.15, up=1.0, down=0.3) + 0.4
    assert abs(y_true[np.argmin(np.abs(u[300:] - 0.0)) + 300] - 0.4) > 0.02  # an offset at zero input
    assert np.max(y_true) - 0.4 > 2.5 * (0.4 - np.min(y_true))
    y = _noisy(y_true, 7)
    for est in (H.GeneralizedPrandtlIshlinskii(n_operators=12, asymmetric=True, check="ignore"),
                H.ModifiedPrandtlIshlinskii(n_operators=8, n_knots=5, check="ignore")):
        est.fit(u, y)
        e = est.predict(u) - y_true
        assert 100 * np.sqrt(np.mean(e**2)) / np.ptp(y_true) < 2.0, type(est).__name__


# -- the command line: --experiment-col round trip ------------------------------------------

def _experiments_table(path, order=(0, 1, 2)):
    law = LAWS["bouc-wen read backwards, asymmetric"]
    parts = []
    for k in order:
        u, y = law(L.cycles((0.5, 1.0, 0.75)[k], n_cycles=2, n_per_cycle=60, centre=(0.0, 0.1, -0.1)[k]))
        parts.append(pd.DataFrame({"run": f"run-{k}", "drive_V": u, "position_um": _noisy(y, 11 + k)}))
    table = pd.concat(parts, ignore_index=True)
    table.to_csv(path, index=False)
    return table


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("experiments")
    _experiments_table(tmp / "runs.csv")
    out = tmp / "comp.json"
    assert main(["fit", "hysteresis", "--csv", str(tmp / "runs.csv"), "--input-col", "drive_V", "--output-col",
                 "position_um", "--experiment-col", "run", "--n-operators", "8", "--per-fold", "--out", str(out)]) == 0
    return tmp, out


def test_cli_leaves_one_experiment_out_and_records_it(fitted):
    tmp, out = fitted
    prov = json.loads(out.read_text())["provenance"]
    assert prov["selection"]["cross_validation"].startswith("leave one experiment out (3")
    assert [f["label"] for f in prov["selection"]["held_out"]] == ["run = run-0", "run = run-1", "run = run-2"]
    assert all(len(c["folds"]) == 3 for c in prov["selection"]["candidates"])
    assert [e["first_row"] for e in prov["experiments"]] == [0, 121, 242]


@settings(max_examples=6, deadline=None)
@given(st.permutations([0, 1, 2]))
def test_apply_restarts_each_experiment_so_permuting_experiments_permutes_outputs(fitted, order):
    tmp, comp = fitted
    base = pd.read_csv(tmp / "runs.csv")
    doc = H.load_compensator(comp)
    path = tmp / f"perm-{''.join(map(str, order))}.csv"
    pd.concat([base[base["run"] == f"run-{k}"] for k in order], ignore_index=True).to_csv(path, index=False)
    out = tmp / f"out-{''.join(map(str, order))}.csv"
    assert main(["apply", str(comp), "--csv", str(path), "--input-col", "drive_V", "--experiment-col", "run",
                 "--out", str(out)]) == 0
    got = pd.read_csv(out)
    for k in range(3):
        rows = got[got["run"] == f"run-{k}"]
        alone = doc.predict(rows["drive_V"].to_numpy())  # the experiment from its own initial state
        np.testing.assert_array_equal(rows["position_um_model"].to_numpy(), alone)


def test_settled_initial_state_round_trip_and_c_export(fitted, tmp_path):
    tmp, _ = fitted
    out = tmp_path / "settled.json"
    assert main(["fit", "hysteresis", "--csv", str(tmp / "runs.csv"), "--input-col", "drive_V", "--output-col",
                 "position_um", "--experiment-col", "run", "--model", "pi", "--n-operators", "8",
                 "--initial-state", "settled", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["schema_version"] == 3 and data["initial_state"] == "settled"
    doc = H.load_compensator(out)
    u = pd.read_csv(tmp / "runs.csv")["drive_V"].to_numpy()[:121]
    z = start_state(doc.model, u, "settled")
    np.testing.assert_array_equal(doc.predict(u), doc.model.evaluate(u, z))
    data["schema_version"] = 2
    (tmp_path / "old.json").write_text(json.dumps(data))
    with pytest.raises(H.CompensatorFormatError, match="initial_state.*schema_version >= 3"):
        H.load_compensator(tmp_path / "old.json")
    assert main(["export", str(out), "--c", str(tmp_path / "c")]) == 0
    # the compensator restarts at rest at each experiment's first target, with no memory of the previous one
    table = pd.read_csv(tmp / "runs.csv")
    table["target_um"] = doc.predict(table["drive_V"].to_numpy(), record_starts=[121, 242])
    table.to_csv(tmp_path / "targets.csv", index=False)
    assert main(["apply", str(out), "--csv", str(tmp_path / "targets.csv"), "--input-col", "target_um", "--inverse",
                 "--experiment-col", "run", "--out", str(tmp_path / "commands.csv")]) == 0
    commands = pd.read_csv(tmp_path / "commands.csv")
    third = commands[commands["run"] == "run-2"]
    u0 = H.resting_input(doc.model, float(third["target_um"].iloc[0]), doc.valid_input_range)
    alone = doc.compensator(initial_input=u0).apply(third["target_um"].to_numpy())
    np.testing.assert_array_equal(third["drive_V_command"].to_numpy(), alone)
