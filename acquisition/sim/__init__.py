"""The simulated DH-CVT rig: compiled physics (``physics``) behind the Rig protocol (``SimRig``)."""

from dhcvt.acquisition.sim.simrig import TRUTH_KEYS, SimRig

__all__ = ["SimRig", "TRUTH_KEYS"]
