"""Optional authentication of protocol-v2 datagrams: HMAC-SHA256 with a pre-shared key.

Where the rig's network is shared with other machines every datagram carries a tag (as SROS2,
OPC UA and CIP Security authenticate every message). ``acquisition/remote/PROTOCOL.md``
("Authentication") gives the framing; in short, a sealed datagram is

    header (flags bit 15 set) | body | counter (!Q) | tag (32 bytes)

with ``tag = HMAC-SHA256(key, direction || header | body | counter)`` (RFC 2104 with SHA-256,
FIPS 180-4), ``direction`` the byte ``b'H'`` host → target or ``b'T'`` target → host (a datagram
reflected back to its sender does not verify). ``counter`` is the sender's per-direction datagram
counter: it starts at the sender's wall clock in microseconds and grows by one per datagram, so a
counter never repeats across restarts. The receiver keeps a replay window (:class:`ReplayWindow`,
the highest counter and the 64 below it, as IPsec's anti-replay window, RFC 4303 §3.4.3): a
counter seen before or older than the window is a replay, dropped and counted, never applied.

Examples
--------
>>> key = bytes(range(32))
>>> sealer = Sealer(key, HOST_TO_TARGET, start=1000)
>>> sealed = sealer.seal(b"DHCV" + bytes(12))
>>> opened, counter = open_datagram(sealed, key, HOST_TO_TARGET)
>>> opened == b"DHCV" + bytes(12), counter
(True, 1000)
>>> window = ReplayWindow(); window.accept(counter), window.accept(counter)
(True, False)
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import os
import struct
import time
from pathlib import Path

from dhcvt.acquisition.errors import RigError

#: Header flag (bit 15 of ``flags``): the datagram carries the counter and tag trailer.
FLAG_AUTHENTICATED = 0x8000
HOST_TO_TARGET = b"H"
TARGET_TO_HOST = b"T"
TAG_BYTES = 32
_COUNTER = struct.Struct("!Q")
#: Bytes a sealed datagram adds: counter and tag.
TRAILER_BYTES = _COUNTER.size + TAG_BYTES
#: Counters below the highest one seen that are still accepted once (reordering on the link).
REPLAY_WINDOW = 64
#: Shortest key, bytes (RFC 2104 §3: at least the hash's output length is recommended; 16 is the floor).
MIN_KEY_BYTES = 16
_HEADER_BYTES = 16


class AuthError(RigError):
    """A datagram that does not authenticate: ``reason`` is ``'unauthenticated'``, ``'bad_tag'``
    or ``'replayed'``."""

    def __init__(self, reason: str, text: str) -> None:
        super().__init__(text)
        self.reason = reason


def load_key(path: str | os.PathLike[str]) -> bytes:
    """The pre-shared key of a key file: hexadecimal digits (whitespace and ``#`` comment lines
    ignored), at least 32 digits (16 bytes); 64 digits (32 bytes) recommended.

    Make one with ``python -c "import secrets; print(secrets.token_hex(32))" > rig.key`` and give
    the same file to the host (``--key-file``) and the target.

    Raises
    ------
    RigError
        The file is missing or unreadable, holds a non-hexadecimal character, an odd number of
        digits, or fewer than 32 digits (the message names the file and what was expected).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise RigError(f"--key-file {p}: cannot read the key file ({exc}); expected a text file of hexadecimal "
                       "digits") from None
    digits = "".join("".join(line.split()) for line in text.splitlines() if not line.lstrip().startswith("#"))
    try:
        key = bytes.fromhex(digits)
    except ValueError:
        raise RigError(f"--key-file {p}: expected hexadecimal digits only (an even number; whitespace and '#' "
                       "comment lines ignored)") from None
    if len(key) < MIN_KEY_BYTES:
        raise RigError(f"--key-file {p}: key of {len(key)} bytes; expected at least {MIN_KEY_BYTES} bytes "
                       f"({2 * MIN_KEY_BYTES} hexadecimal digits; 64 digits recommended)")
    return key


def is_authenticated(data: bytes) -> bool:
    """Whether a datagram says it carries the trailer (header flag bit 15)."""
    return len(data) >= _HEADER_BYTES and bool(int.from_bytes(data[6:8], "big") & FLAG_AUTHENTICATED)


def tag(key: bytes, direction: bytes, data: bytes) -> bytes:
    """``HMAC-SHA256(key, direction || data)``, 32 bytes."""
    return hmac.new(key, direction + data, hashlib.sha256).digest()


class Sealer:
    """Seals the datagrams one side sends in one direction (its counter).

    Parameters
    ----------
    key : bytes
        The pre-shared key.
    direction : bytes
        :data:`HOST_TO_TARGET` or :data:`TARGET_TO_HOST`.
    start : int, optional
        First counter (default: the wall clock in microseconds).
    """

    def __init__(self, key: bytes, direction: bytes, *, start: int | None = None) -> None:
        self.key = bytes(key)
        self.direction = direction
        self.counter = int(time.time_ns() // 1000 if start is None else start)

    def seal(self, data: bytes) -> bytes:
        """``data`` with the authentication flag set, the counter and the tag appended."""
        if len(data) < _HEADER_BYTES:
            raise ValueError(f"Sealer.seal: {len(data)} bytes; expected a datagram with its 16-byte header")
        flags = int.from_bytes(data[6:8], "big") | FLAG_AUTHENTICATED
        body = data[:6] + flags.to_bytes(2, "big") + data[8:] + _COUNTER.pack(self.counter)
        self.counter += 1
        return body + tag(self.key, self.direction, body)


def open_datagram(data: bytes, key: bytes, direction: bytes) -> tuple[bytes, int]:
    """Verify a sealed datagram; the datagram as it was before sealing (flag cleared) and its counter.

    Raises
    ------
    AuthError
        ``'unauthenticated'`` (no trailer), ``'bad_tag'`` (the tag does not verify with ``key``).
        The replay check is the receiver's :class:`ReplayWindow`.
    """
    if not is_authenticated(data) or len(data) < _HEADER_BYTES + TRAILER_BYTES:
        raise AuthError("unauthenticated", "datagram without an authentication tag")
    body, got = data[:-TAG_BYTES], data[-TAG_BYTES:]
    if not hmac.compare_digest(tag(key, direction, body), got):
        raise AuthError("bad_tag", "datagram tag does not verify with the key")
    (counter,) = _COUNTER.unpack_from(body, len(body) - _COUNTER.size)
    flags = int.from_bytes(body[6:8], "big") & ~FLAG_AUTHENTICATED
    inner = body[:6] + flags.to_bytes(2, "big") + body[8:-_COUNTER.size]
    return inner, int(counter)


class ReplayWindow:
    """Anti-replay window on one direction's counter: the highest counter seen and the
    :data:`REPLAY_WINDOW` below it (RFC 4303 §3.4.3)."""

    def __init__(self, floor: int = -1) -> None:
        self.highest = int(floor)
        self._seen = 0  # bit i: counter highest - i seen

    def accept(self, counter: int) -> bool:
        """True (and remembered) for a counter not seen before and within the window."""
        if counter > self.highest:
            shift = counter - self.highest
            self._seen = ((self._seen << shift) | 1) & ((1 << REPLAY_WINDOW) - 1) if shift < REPLAY_WINDOW else 1
            self.highest = counter
            return True
        age = self.highest - counter
        if age >= REPLAY_WINDOW or self._seen >> age & 1:
            return False
        self._seen |= 1 << age
        return True


def warn_if_exposed(host: str, key: bytes | None) -> str | None:
    """The warning a target prints when it listens on a non-loopback address without a key."""
    if key is not None:
        return None
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = host == "localhost"
    if loopback:
        return None
    return (f"warning: listening on {host} without a key: any machine that reaches this port can send datagrams "
            "(only the session's host address and port are accepted); give --key-file on a shared network")


__all__ = ["AuthError", "FLAG_AUTHENTICATED", "HOST_TO_TARGET", "REPLAY_WINDOW", "ReplayWindow", "Sealer",
           "TAG_BYTES", "TARGET_TO_HOST", "TRAILER_BYTES", "is_authenticated", "load_key", "open_datagram", "tag",
           "warn_if_exposed"]
