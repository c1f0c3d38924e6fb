"""Rig backends by name: what ``dhcvt acquire --backend`` selects.

``'sim'``
    The simulated rig, ``acquisition.sim.SimRig(load_rig_params(rig), seed=seed)`` (imported
    lazily so that plans and the run loop do not pull in the simulator).
``'remote'``
    The remote real-time target client; not available yet (its own issue).
"""

from __future__ import annotations

from acquisition.errors import RigError
from acquisition.rig import Rig
from hysteresis.errors import InvalidParameterError

BACKEND_NAMES = ("sim", "remote")


def make_rig(backend: str, *, rig: str = "as-built", seed: int = 0, address: str | None = None) -> Rig:
    """Build a rig backend.

    Parameters
    ----------
    backend : {'sim', 'remote'}
        Which backend.
    rig : str
        Rig parameter set: ``'as-built'``, ``'as-simulated'`` or a path to a TOML file (see
        ``acquisition.rig_params.load_rig_params``).
    seed : int
        Seed of the simulator's noise (ignored by hardware).
    address : str, optional
        Network address of a remote target (``'remote'`` only).

    Returns
    -------
    Rig

    Raises
    ------
    InvalidParameterError
        For an unknown backend name.
    RigError
        For a backend that cannot be built here (``'remote'`` for now).
    """
    if backend == "sim":
        from acquisition.rig_params import load_rig_params
        from acquisition.sim import SimRig

        return SimRig(load_rig_params(rig), seed=seed)
    if backend == "remote":
        where = f" at {address}" if address else ""
        raise RigError(
            f"backend 'remote'{where}: the remote real-time target client is not available yet; "
            "use --backend sim"
        )
    raise InvalidParameterError(f"backend {backend!r} unknown; expected one of {list(BACKEND_NAMES)}")


__all__ = ["BACKEND_NAMES", "make_rig"]
