"""Validation: closed-loop runs with and without compensation, the demo pipeline, the report,
the rig calibrated from data and the robustness study over rigs drawn within tolerances.

This layer sits above acquisition and identification: it runs plans on a rig backend
(:mod:`dhcvt.acquisition`), fits and evaluates the datasets they write (:mod:`dhcvt.ident`,
:mod:`dhcvt.datasets`) and writes the metrics, figures and the HTML report. :mod:`.calibration` writes a rig file back
from identification results (report §6.2 rec. 4); :mod:`.robustness` validates a compensator on
many drawn rigs (:mod:`.rig_sampling`), locally or on a Dask cluster.
"""
