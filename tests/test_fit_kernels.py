"""load_fit_kernels loads every compiled kernel the model choice calls, so forked workers load none.

Run in a fresh interpreter: in this test process other tests may already have loaded kernels,
which would hide one that load_fit_kernels misses.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

_CHILD = textwrap.dedent(
    """
    import json
    import numpy as np
    from numba.core.registry import CPUDispatcher
    from dhcvt.hysteresis import play
    from dhcvt.hysteresis.selection import select_model

    def loaded():
        return {f"{name}{sig}" for name, obj in vars(play).items() if isinstance(obj, CPUDispatcher)
                for sig in obj.signatures}

    before = loaded()
    play.load_fit_kernels()
    warmed = loaded()
    # two records with minor loops (the demo's minor-loops and sweep: leave-one-experiment-out folds)
    t = np.linspace(0.0, 1.0, 600)
    u1 = 1.5 * np.sin(2 * np.pi * 12 * t) * (1.0 - 0.9 * t)  # reversals at many levels (Preisach)
    u2 = 1.4 * np.sin(2 * np.pi * 8 * t) * (0.1 + 0.9 * t)
    u = np.concatenate([u1, u2])
    y = 0.8 * u - 0.1 * np.sign(np.gradient(u))  # output lags the input: a counter-clockwise loop
    selection = select_model(u, y, record_starts=[u1.size], check="ignore")
    fitted = [r.candidate.label for r in selection.results if not r.undetermined]
    print(json.dumps({"before": sorted(before), "warmed": sorted(warmed - before),
                      "missed": sorted(loaded() - warmed), "fitted": fitted}))
    """
)


def test_the_model_choice_loads_no_kernel_after_load_fit_kernels() -> None:
    done = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, check=True, timeout=600)
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["before"] == []  # a fresh process: nothing was loaded before
    assert len(result["warmed"]) >= 7  # plain, general and generalized PI kernels, two input layouts
    kinds = {label.split("(")[0] for label in result["fitted"]}
    assert {"pi", "modified-pi", "generalized-pi", "preisach"} <= kinds  # every family was fitted ...
    assert result["missed"] == []  # ... and none of them needed a kernel that was not loaded already
