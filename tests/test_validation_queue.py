"""Validation runs started before their documents exist (the demo starts them while it fits).

The free-space check covers every run before the first one starts, so a run whose compensator
or friction document is not written yet is sized by its plan without it: that is only right if
the plug-in documents change neither the plan's duration nor its logged columns, which the
first test checks on the real plans and documents.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from dhcvt import hysteresis as H
from dhcvt.acquisition.errors import InvalidParameterError
from dhcvt.validation.runs import ValidationQueue, default_runs, planned_validation_bytes


def _write_documents(comp_path, friction_path) -> None:
    t = np.linspace(0.0, 1.0, 2000)
    u = 20.0 * (1 - 0.5 * t) * np.sin(2 * np.pi * 3 * t)
    model = H.PrandtlIshlinskii(n_operators=8).fit(u, 0.01 * u + 0.002 * np.tanh(np.gradient(u)))
    H.save_compensator(comp_path, model, input_name="motor_angle_rad", input_unit="rad",
                       output_name="sphere_angle_rad", output_unit="rad")
    friction_path.write_text(json.dumps({
        "format": "dhcvt-friction",
        "input": {"coulomb_torque_Nm": 0.3, "viscous_Nm_s_per_rad": 0.004},
        "output": {"coulomb_torque_Nm": 0.27, "viscous_Nm_s_per_rad": 0.002},
    }), encoding="utf-8")


def test_runs_are_sized_the_same_before_and_after_their_documents_are_written(tmp_path):
    comp, fr = tmp_path / "compensator.json", tmp_path / "friction.json"
    runs = default_runs(comp, fr, cpa_options={"motion_time_s": 22.0}, ratio_feedback=True)
    assert any(dict(r.options).get("compensator") for r in runs)
    before = planned_validation_bytes(runs, 1e-3, ("drive_torque_Nm",), 32)
    _write_documents(comp, fr)
    after = planned_validation_bytes(runs, 1e-3, ("drive_torque_Nm",), 32)
    assert before == after > 0
    # and a document that is missing is not sized as if the run were shorter: the CPA run with
    # the compensator takes what the CPA run without one takes
    by_label = {r.label: planned_validation_bytes([r], 1e-3) for r in runs}
    assert by_label["cpa-hysteresis"] == by_label["cpa-off"]


def test_a_run_label_the_queue_does_not_hold_is_refused(tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    runs = default_runs(tmp_path / "compensator.json")
    with ThreadPoolExecutor(1) as threads:
        queue = ValidationQueue(tmp_path / "validation", runs, executor=threads, check_space=False)
        with pytest.raises(InvalidParameterError, match="'cpa-offf'"):
            queue.start(["cpa-offf"])
    assert (tmp_path / "validation" / "datasets").is_dir()


def test_runs_started_from_two_threads_at_once_start_once_each(tmp_path):
    """The demo starts the friction-only runs from the friction fit's done-callback (the
    executor's thread) while its own thread starts every run left: each run starts once (twice,
    the second run would find the first one's dataset and fail)."""
    import threading
    from concurrent.futures import Future

    class SlowRecordingExecutor:
        """Submissions recorded, each slow enough that two unguarded start() calls overlap."""

        def __init__(self):
            self.labels: list[str] = []
            self.lock = threading.Lock()

        def submit(self, fn, *args, **kwargs):
            time.sleep(0.02)
            with self.lock:
                self.labels.append(args[0].label)
            future: Future = Future()
            future.set_result(("complete", None))
            return future

    _write_documents(tmp_path / "compensator.json", tmp_path / "friction.json")
    runs = default_runs(tmp_path / "compensator.json", tmp_path / "friction.json")
    for attempt in range(5):
        executor = SlowRecordingExecutor()
        queue = ValidationQueue(tmp_path / f"validation-{attempt}", runs, executor=executor, check_space=False)
        friction_only = [r.label for r in runs if r.friction_compensation and not r.hysteresis_compensation]
        go = threading.Barrier(2)

        def start_friction_runs(queue=queue, go=go, friction_only=friction_only):
            go.wait()
            queue.start(friction_only)

        other = threading.Thread(target=start_friction_runs)
        other.start()
        go.wait()
        queue.start()
        other.join()
        assert sorted(executor.labels) == sorted(r.label for r in runs), executor.labels
