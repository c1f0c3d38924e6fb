"""The target side: control layers executed every period beside the rig, fed by set-point blocks.

* :mod:`~acquisition.target.blocks` — set-point and sample block layouts (numpy dtypes keyed by
  target period), modes, flags, status bits;
* :mod:`~acquisition.target.executor` — the :class:`TargetExecutor` interface and the documents
  it is configured with;
* :mod:`~acquisition.target.documents` — the control parameter document built from a rig and a
  plan's tuning;
* :mod:`~acquisition.target.reference` — the per-period control step in plain Python (the
  definition);
* :mod:`~acquisition.target.kernel` — the same step compiled (numba), with the simulator's physics
  in the same call;
* :mod:`~acquisition.target.sim_target` — the simulator as a target (``--backend sim``, serve-sim).
"""
