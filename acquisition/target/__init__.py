"""The target side: control layers executed every period beside the rig, fed by set-point blocks.

* :mod:`~acquisition.target.blocks` — set-point and sample block layouts (numpy dtypes keyed by
  target period), modes, flags, status bits;
* :mod:`~acquisition.target.executor` — the :class:`TargetExecutor` interface and the documents
  it is configured with;
* :mod:`~acquisition.target.documents` — the control parameter document built from a rig and a
  plan's tuning;
* :mod:`~acquisition.target.reference` — the per-period control step in plain Python (the
  definition, and the oracle the compiled step is tested against);
* ``c/`` — the one compiled form of that step: portable C99, no heap, one state struct, every
  hysteresis family, configured at run time from a packed layout;
* :mod:`~acquisition.target.layout` — the layout: the documents packed into one binary block;
* :mod:`~acquisition.target.cstep` — the C step built on first use, cached, loaded with ctypes;
* :mod:`~acquisition.target.sim_target` — the simulator as a target (``--backend sim``, serve-sim):
  the simulator's physics driving the C step (software in the loop);
* :mod:`~acquisition.target.host` — the host's block-rate loop (plan → set-points → target → samples);
* :mod:`~acquisition.target.cexport` — the C step's sources and the documents' layout file for a C target;
* :mod:`~acquisition.target.conformance` — checks any executor against the interface.
"""
