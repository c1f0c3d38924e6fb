"""Software in the loop: ``dhcvt validate --backend sim`` runs the compiled C step, and its rows are the Python step's.

For a generalized-PI, a modified-PI and a KP Preisach compensator (fitted to the test's own PI law,
:mod:`test_target_model_families`), the validation's CPA datasets (report table 5.1, full length)
say in their provenance that the C step ran, with which layout; the logged commands, replayed
through the Python reference step (:mod:`acquisition.target.reference`, the definition) from the
dataset's own raw counters and the plan's set-points, agree to 1e-9 relative.
"""

from __future__ import annotations

import numpy as np
import pytest

from dhcvt.acquisition.target import cstep

pytestmark = pytest.mark.skipif(not cstep.available(), reason="no C compiler")


@pytest.mark.slow
@pytest.mark.parametrize("kind, family", [("generalized", "generalized PI"), ("modified", "modified PI"),
                                          ("preisach", "KP Preisach")])
def test_validate_runs_the_c_step_and_its_rows_equal_the_python_step(tmp_path, kind, family):
    from test_target_model_families import family_compensator

    from dhcvt.acquisition.plan import RigInfo
    from dhcvt.acquisition.plans import make_plan
    from dhcvt.acquisition.plans.base import BASE_COLUMNS
    from dhcvt.acquisition.rig_params import load_rig_params
    from dhcvt.acquisition.target.layout import layout_hash, pack_documents
    from dhcvt.acquisition.target.reference import run_recorded
    from dhcvt.cli import main
    from dhcvt.datasets.dataset import read_dataset
    from dhcvt.hysteresis.io import save_compensator

    inv = family_compensator(kind).inverse
    comp_path = tmp_path / "comp.json"
    save_compensator(comp_path, inv.forward, input_name="motor_angle_rad", input_unit="rad",
                     output_name="sphere_angle_rad", output_unit="rad", valid_input_range=inv.valid_input_range)
    out = tmp_path / "validation"
    assert main(["validate", "--backend", "sim", "--compensator", str(comp_path), "--out", str(out), "--quiet",
                 "--staircase-option", "ratio_min=-0.5", "--staircase-option", "ratio_max=0.5"]) == 0
    datasets = sorted(p.parent for p in out.rglob("meta.json") if "cpa" in p.parent.name)
    assert datasets, sorted(str(p) for p in out.rglob("meta.json"))
    params = load_rig_params("as-built")
    compensated = 0
    for path in datasets:
        ds = read_dataset(path)
        step = ds.meta["rig"]["control_step"]
        assert step["runs"] == "C", step
        if step["compensator_family"] != family:
            continue
        compensated += 1
        # the documents of that run, packed again, are the layout the C step reported it ran
        cpa = make_plan("cpa", compensator=str(comp_path))
        docs = cpa.begin(RigInfo(params.control_period_s, params.encoders, params))
        assert step["layout_sha256"] == layout_hash(pack_documents(docs))
        n = len(ds.data)
        assert n == cpa.end_period + 1 == 40001  # the full table 5.1 run
        sp = cpa.setpoints(0, n)
        counts = ds.data[["flywheel_counts", "load_counts", "motor_counts"]].to_numpy(dtype=np.int64)
        ref = run_recorded(docs, sp, counts)
        for column in BASE_COLUMNS:  # every command column the dataset logs, output by output
            logged = ds.data[column].to_numpy(dtype=float)
            expected = ref[column].astype(float)
            scale = float(np.max(np.abs(expected)))
            np.testing.assert_allclose(logged, expected, rtol=1e-9, atol=1e-9 * scale, err_msg=column)
    assert compensated >= 1
