"""dhcvt: system identification and hysteresis compensation for the Dual-Hemi CVT rig.

The libraries install under this one namespace (each from the folder the design card names):

* :mod:`dhcvt.hysteresis` – the models (play operator, Prandtl-Ishlinskii family), inverses,
  compensator documents and C export; pure mathematics;
* :mod:`dhcvt.datasets` – the dataset format: reader, crash-safe writer, recovery, log import;
* :mod:`dhcvt.ident` – identification from datasets: angles, velocities, ratio, friction and
  hysteresis fits, validation metrics;
* :mod:`dhcvt.acquisition` – rig backends (simulator, remote real-time target), control layers,
  experiment plans, the run loop;
* :mod:`dhcvt.validation` – closed-loop validation runs, the demo pipeline, the HTML report;
* :mod:`dhcvt.cli` and :mod:`dhcvt.commands` – the ``dhcvt`` command line.
"""

__version__ = "0.1.0"
