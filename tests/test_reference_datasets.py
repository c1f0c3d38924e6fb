"""The reference datasets committed under datasets/reference keep loading and keep their physics.

They are golden files of the dataset format v1 (the reader must keep accepting them) and small
real inputs for identification; how each was made is in datasets/README.md.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from dhcvt.datasets.dataset import read_dataset
from dhcvt.ident.friction import fit_friction
from dhcvt.ident.validation_metrics import staircase_metrics

REFERENCE = Path(__file__).resolve().parents[1] / "datasets" / "reference"


def test_every_reference_dataset_reads_with_its_checksum():
    paths = sorted(p for p in REFERENCE.iterdir() if p.is_dir())
    assert len(paths) >= 2
    for path in paths:
        ds = read_dataset(path)  # validates columns, units, monotonic time and the checksum
        assert ds.status == "complete"
        assert not ds.truth_columns  # recorded without simulator truth, like a real rig
        assert ds.meta["rig"]["parameters"]["name"] == "as-built"


def test_input_friction_from_the_reference_spin_down_matches_its_rig_file():
    ds = read_dataset(REFERENCE / "spin-down-as-built")
    rig = ds.rig_parameters["input_friction"]
    res = fit_friction([ds])
    # requirement: within 5 % from spin-downs (the rig parameters in meta.json are the simulator's)
    assert res.input.coulomb_torque_Nm == pytest.approx(rig["coulomb_torque_Nm"], rel=0.05)
    assert res.input.viscous_Nm_s_per_rad == pytest.approx(rig["viscous_Nm_s_per_rad"], rel=0.05)


def test_reference_staircase_shows_the_as_built_hysteresis():
    m = staircase_metrics(read_dataset(REFERENCE / "staircase-as-built"))
    # report §5.4 exp. 3: zero commanded is ≈ +0.3 coming down, ≈ −0.3 going up
    assert 0.4 <= m["loop_width_at_zero"] <= 0.8
    assert m["ratio_error_rms"] > 0.2
