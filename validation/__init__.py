"""Validation: closed-loop runs with and without compensation, the demo pipeline, the report.

This layer sits above acquisition and identification: it runs plans on a rig backend
(:mod:`dhcvt.acquisition`), fits and evaluates the datasets they write (:mod:`dhcvt.ident`,
:mod:`dhcvt.datasets`) and writes the metrics, figures and the HTML report.
"""
