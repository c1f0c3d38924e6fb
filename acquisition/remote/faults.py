"""Fault injection for the target protocol: a UDP proxy that drops, delays, duplicates, reorders.

:class:`FaultProxy` sits between a ``RemoteTarget`` and a target (``TargetServer``): the client
talks to the proxy's address, the proxy forwards to the target and back, applying one
:class:`FaultRule` per direction (``'up'``: client → target, ``'down'``: target → client). Rules
count only the datagrams of their ``msg_types`` (default: SETPOINTS up, TELEMETRY down), 0-based,
after the first ``start_after``; the pattern is deterministic (by index), or random with a seeded
generator (``drop_probability``, ``seed``: the same seed drops the same datagram indices).

Examples
--------
>>> rule = FaultRule(drop_every=10)          # drop datagrams 9, 19, 29, ... of the direction
>>> rule.action(9), rule.action(10)
('drop', 'pass')
"""

from __future__ import annotations

import heapq
import itertools
import math
import select
import socket
import threading
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from dhcvt.acquisition.remote import protocol as P


@dataclass(frozen=True)
class FaultRule:
    """What the proxy does to the *i*-th matching datagram of one direction.

    Parameters
    ----------
    msg_types : tuple of int
        Message types the rule counts and acts on (``protocol.MSG_*``); ``()`` means all.
    start_after : int
        Leave the first this many matching datagrams alone.
    drop_every, duplicate_every, delay_every, reorder_every : int
        Act on datagram *i* (counted after ``start_after``) when ``(i + 1) % n == 0``; 0 never.
        Reordering holds the datagram and sends it right after the next matching one (or after
        ``hold_max_s`` when none comes).
    drop_burst : tuple of (int, int), optional
        Drop the datagrams with index in ``[first, first + count)`` (a burst outage).
    delay_s : float
        Extra delay of the delayed datagrams, s.
    hold_max_s : float
        Longest time a reordered datagram is held, s.
    drop_probability : float
        Drop each matching datagram with this probability (independently; 0 never).
    seed : int
        Seed of the random drops (``numpy.random.default_rng``).
    """

    msg_types: tuple[int, ...] = ()
    start_after: int = 0
    drop_every: int = 0
    duplicate_every: int = 0
    delay_every: int = 0
    reorder_every: int = 0
    drop_burst: tuple[int, int] | None = None
    delay_s: float = 0.0
    hold_max_s: float = 0.05
    drop_probability: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        p = self.drop_probability
        if not (isinstance(p, (int, float)) and 0.0 <= p < 1.0):
            raise ValueError(f"FaultRule.drop_probability must be in [0, 1), got {p!r}")
        for name in ("start_after", "drop_every", "duplicate_every", "delay_every", "reorder_every"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 0):
                raise ValueError(f"FaultRule.{name} must be an int >= 0, got {v!r}")
        for name in ("delay_s", "hold_max_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 10.0):
                raise ValueError(f"FaultRule.{name} must be in [0, 10] s, got {v!r}")
        if self.drop_burst is not None and not (len(self.drop_burst) == 2 and all(
                isinstance(x, int) and x >= 0 for x in self.drop_burst)):
            raise ValueError(f"FaultRule.drop_burst must be (first, count) of ints >= 0, got {self.drop_burst!r}")

    def matches(self, msg_type: int) -> bool:
        return not self.msg_types or msg_type in self.msg_types

    def action(self, index: int) -> str:
        """``'pass'``, ``'drop'``, ``'duplicate'``, ``'delay'`` or ``'reorder'`` for matching datagram ``index``."""
        i = index - self.start_after
        if i < 0:
            return "pass"
        if self.drop_probability > 0.0:
            # one uniform draw per index, reproducible without keeping generator state
            u = np.random.default_rng([self.seed, i]).random()
            if u < self.drop_probability:
                return "drop"
        if self.drop_burst is not None and self.drop_burst[0] <= i < self.drop_burst[0] + self.drop_burst[1]:
            return "drop"
        for name, n in (("drop", self.drop_every), ("duplicate", self.duplicate_every),
                        ("delay", self.delay_every), ("reorder", self.reorder_every)):
            if n and (i + 1) % n == 0:
                return name
        return "pass"

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["msg_types"] = list(self.msg_types)
        d["drop_burst"] = None if self.drop_burst is None else list(self.drop_burst)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FaultRule:
        d = dict(d)
        d["msg_types"] = tuple(d.get("msg_types", ()))
        if d.get("drop_burst") is not None:
            d["drop_burst"] = tuple(d["drop_burst"])
        return cls(**d)


class FaultProxy:
    """UDP proxy on loopback applying :class:`FaultRule` s to the traffic of one client.

    Parameters
    ----------
    target : (str, int)
        The target's address.
    up, down : FaultRule, optional
        Rules for client → target and target → client (default: SETPOINTS up, TELEMETRY down, no faults).
    host : str
        Address to listen on (an ephemeral port).

    Attributes
    ----------
    stats : dict
        Per direction: ``forwarded``, ``dropped``, ``duplicated``, ``delayed``, ``reordered``.
    """

    def __init__(self, target: tuple[str, int], *, up: FaultRule | None = None, down: FaultRule | None = None,
                 host: str = "127.0.0.1") -> None:
        self.up = up or FaultRule(msg_types=(P.MSG_SETPOINTS,))
        self.down = down or FaultRule(msg_types=(P.MSG_TELEMETRY,))
        self._listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._listen.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self._listen.bind((host, 0))
        self._listen.setblocking(False)
        self._upstream = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._upstream.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self._upstream.connect(target)
        self._upstream.setblocking(False)
        self._client: tuple[str, int] | None = None
        self._index = {"up": 0, "down": 0}
        self._held: dict[str, tuple[float, bytes] | None] = {"up": None, "down": None}
        self._queue: list[tuple[float, int, str, bytes]] = []
        self._tie = itertools.count()
        self.stats = {d: dict.fromkeys(("forwarded", "dropped", "duplicated", "delayed", "reordered"), 0)
                      for d in ("up", "down")}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def address_text(self) -> str:
        host, port = self._listen.getsockname()[:2]
        return f"{host}:{port}"

    def start(self) -> FaultProxy:
        self._thread = threading.Thread(target=self._run, name="dhcvt-fault-proxy", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        for s in (self._listen, self._upstream):
            try:
                s.close()
            except OSError:
                pass

    def __enter__(self) -> FaultProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- forwarding ---------------------------------------------------------------------------
    def _emit(self, direction: str, data: bytes) -> None:
        try:
            if direction == "up":
                self._upstream.send(data)
            elif self._client is not None:
                self._listen.sendto(data, self._client)
        except OSError:
            return  # the far end is gone; the endpoints' own timeouts report it
        self.stats[direction]["forwarded"] += 1

    def _schedule(self, at_s: float, direction: str, data: bytes) -> None:
        heapq.heappush(self._queue, (at_s, next(self._tie), direction, data))

    def _on_datagram(self, direction: str, data: bytes) -> None:
        rule = self.up if direction == "up" else self.down
        try:
            msg_type = P.decode_header(data).msg_type
        except P.ProtocolError:
            msg_type = -1
        if not rule.matches(msg_type):
            self._emit(direction, data)
            return
        action = rule.action(self._index[direction])
        self._index[direction] += 1
        now = time.monotonic()
        st = self.stats[direction]
        if action == "drop":
            st["dropped"] += 1
            return
        if action == "reorder" and self._held[direction] is None:
            st["reordered"] += 1
            self._held[direction] = (now + rule.hold_max_s, data)
            return
        if action == "delay":
            st["delayed"] += 1
            self._schedule(now + rule.delay_s, direction, data)
        else:
            self._emit(direction, data)
            if action == "duplicate":
                st["duplicated"] += 1
                self._emit(direction, data)
        held = self._held[direction]
        if held is not None:
            self._held[direction] = None
            self._emit(direction, held[1])

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            while self._queue and self._queue[0][0] <= now:
                _, _, direction, data = heapq.heappop(self._queue)
                self._emit(direction, data)
            for direction in ("up", "down"):
                held = self._held[direction]
                if held is not None and held[0] <= now:
                    self._held[direction] = None
                    self._emit(direction, held[1])
            deadlines = [q[0] for q in self._queue[:1]] + [h[0] for h in self._held.values() if h is not None]
            timeout = max(0.0, min([now + 0.02, *deadlines]) - now)
            try:
                readable, _, _ = select.select([self._listen, self._upstream], [], [], timeout)
            except (OSError, ValueError):
                return
            for sock in readable:
                for _ in range(64):
                    try:
                        if sock is self._listen:
                            data, addr = self._listen.recvfrom(65535)
                            self._client = addr
                            direction = "up"
                        else:
                            data = self._upstream.recv(65535)
                            direction = "down"
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        break  # ICMP error of a vanished peer
                    self._on_datagram(direction, data)


__all__ = ["FaultProxy", "FaultRule"]
