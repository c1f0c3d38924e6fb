"""The hardware path: protocol version 2 between the host and a real-time target.

* :mod:`acquisition.remote.protocol`: byte layout of every message (``PROTOCOL.md`` documents it);
* :class:`RemoteTarget` (:mod:`acquisition.remote.client`): the host end; it streams set-point
  blocks ahead of the target's clock and collects every sample block;
* :class:`TargetServer` (:mod:`acquisition.remote.server`): the target end around any target
  executor (:mod:`acquisition.remote.executor`), on its own clock or as fast as asked; what
  ``dhcvt serve-sim`` runs;
* :class:`FaultProxy` (:mod:`acquisition.remote.faults`): a UDP proxy that drops, delays,
  duplicates and reorders datagrams, for fault tests.

The server and the proxy are imported lazily (they pull in threads and the executors).
"""

from __future__ import annotations

from typing import Any

from dhcvt.acquisition.remote.client import RemoteTarget, TargetFaultError, parse_address
from dhcvt.acquisition.remote.protocol import PROTOCOL_VERSION, ProtocolError


def __getattr__(name: str) -> Any:
    if name == "TargetServer":
        from dhcvt.acquisition.remote.server import TargetServer

        return TargetServer
    if name in ("FaultProxy", "FaultRule"):
        from dhcvt.acquisition.remote import faults

        return getattr(faults, name)
    raise AttributeError(f"module 'dhcvt.acquisition.remote' has no attribute {name!r}")


__all__ = ["PROTOCOL_VERSION", "FaultProxy", "FaultRule", "ProtocolError", "RemoteTarget", "TargetFaultError",
           "TargetServer", "parse_address"]
