"""Acquisition: rig backends, control layers, experiment plans, run loop, dataset writer."""
