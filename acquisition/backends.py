"""Rig backends by name: what ``dhcvt acquire --backend`` selects.

``'sim'``
    The simulated rig, ``acquisition.sim.SimRig(load_rig_params(rig), seed=seed)`` (imported
    lazily so that plans and the run loop do not pull in the simulator).
``'remote'``
    A real-time target over protocol version 2: ``acquisition.remote.RemoteTarget(address)``
    (``acquisition/remote/PROTOCOL.md``). The control runs on the target; the host streams the
    plan's set-point blocks ahead (``RemoteTarget.target()`` is the stream target) and logs every
    sample. ``rig`` and ``seed`` are the target's business (give them to ``dhcvt serve-sim``);
    the rig parameters come from the handshake, or from ``rig`` when the target sends none (a
    hardware target such as the C reference target).
"""

from __future__ import annotations

from dhcvt.acquisition.errors import RigError
from dhcvt.acquisition.rig import Rig
from dhcvt.hysteresis.errors import InvalidParameterError

BACKEND_NAMES = ("sim", "remote")


def make_rig(backend: str, *, rig: str | None = None, seed: int = 0, address: str | None = None,
             key_file: str | None = None) -> Rig:
    """Build a rig backend.

    Parameters
    ----------
    backend : {'sim', 'remote'}
        Which backend.
    rig : str, optional
        Rig parameter set: ``'as-built'``, ``'as-simulated'`` or a path to a TOML file (see
        ``acquisition.rig_params.load_rig_params``). The simulator's default is ``'as-built'``; a
        remote target without it takes the parameters from its handshake, or records them as
        unknown (the control documents are then built from ``'as-built'``, never recorded as the
        rig's parameters).
    seed : int
        Seed of the simulator's noise (ignored by hardware).
    address : str, optional
        Network address of a remote target (``'remote'`` only).
    key_file : str, optional
        Pre-shared key file of a remote target that authenticates its datagrams (``'remote'``
        only; :func:`acquisition.remote.auth.load_key`).

    Returns
    -------
    Rig

    Raises
    ------
    InvalidParameterError
        For an unknown backend name.
    RigError
        For ``'remote'`` without an address, or a target that does not answer the handshake.
    """
    if backend == "sim":
        from dhcvt.acquisition.rig_params import load_rig_params
        from dhcvt.acquisition.sim import SimRig

        return SimRig(load_rig_params(rig or "as-built"), seed=seed)
    if backend == "remote":
        if not address:
            raise RigError(
                "backend 'remote' needs the target's address: give --address HOST:PORT (e.g. of "
                "`dhcvt serve-sim`, which prints it)"
            )
        from dhcvt.acquisition.remote import RemoteTarget
        from dhcvt.acquisition.rig_params import load_rig_params

        key = None
        if key_file is not None:
            from dhcvt.acquisition.remote.auth import load_key

            key = load_key(key_file)
        # A target streams set-points (run_plan takes its target() path); it has no per-period
        # read/advance, so it is not a Rig in the protocol's sense.
        return RemoteTarget(  # type: ignore[return-value]
            address, rig_params=None if rig is None else load_rig_params(rig), key=key,
            control_parameters=load_rig_params("as-built"))
    raise InvalidParameterError(f"backend {backend!r} unknown; expected one of {list(BACKEND_NAMES)}")


__all__ = ["BACKEND_NAMES", "make_rig"]
