"""The hardware path: the target protocol, the ``RemoteRig`` client and the simulator served over it.

* :mod:`acquisition.remote.protocol`: byte layout of every message (``PROTOCOL.md`` documents it);
* :class:`RemoteRig` (:mod:`acquisition.remote.client`): the :class:`acquisition.rig.Rig` protocol
  over UDP, what ``make_rig('remote', address='HOST:PORT')`` returns;
* :class:`SimTargetServer` (:mod:`acquisition.remote.server`): a rig (``SimRig``) behind the
  protocol in lock-step or real-time mode, what ``dhcvt serve-sim`` runs;
* :class:`FaultProxy` (:mod:`acquisition.remote.faults`): a UDP proxy that drops, delays,
  duplicates and reorders datagrams, for fault tests.

The server and the proxy are imported lazily (they pull in the simulator / threads).
"""

from __future__ import annotations

from typing import Any

from dhcvt.acquisition.remote.client import RemoteRig, parse_address
from dhcvt.acquisition.remote.protocol import PROTOCOL_VERSION, ProtocolError


def __getattr__(name: str) -> Any:
    if name == "SimTargetServer":
        from dhcvt.acquisition.remote.server import SimTargetServer

        return SimTargetServer
    if name in ("FaultProxy", "FaultRule"):
        from dhcvt.acquisition.remote import faults

        return getattr(faults, name)
    raise AttributeError(f"module 'dhcvt.acquisition.remote' has no attribute {name!r}")


__all__ = ["PROTOCOL_VERSION", "FaultProxy", "FaultRule", "ProtocolError", "RemoteRig", "SimTargetServer",
           "parse_address"]
