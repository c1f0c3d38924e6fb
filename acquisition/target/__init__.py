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
* :mod:`~acquisition.target.sim_target` — the simulator as a target (``--backend sim``, serve-sim);
* :mod:`~acquisition.target.host` — the host's block-rate loop (plan → set-points → target → samples);
* :mod:`~acquisition.target.cexport` — the same step in C (``c/``) with the documents baked in;
* :mod:`~acquisition.target.conformance` — checks any executor against the interface.
"""
