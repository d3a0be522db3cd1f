"""SecOC-style authentication of FAULT_INJECT (docs/bus_faults.md, "Fault injection").

Fault injection changes the plant: only an authorised tool may do it. With a key
configured on the node, a FAULT_INJECT frame carries

- ``Freshness`` (8 bits): the low byte of a freshness value FV = the sender's clock in
  units of FRESHNESS_UNIT_S (a time-based freshness value, as SecOC allows);
- ``Mac`` (24 bits): HMAC-SHA256(key, frame id (2 bytes) | payload bytes 0..4 (kind,
  action, ramp, magnitude, freshness byte) | FV (8 bytes)), truncated to 3 bytes.

The receiver rebuilds FV from the low byte as the value nearest to its own clock (sender
and receiver clocks must agree to within half the 2.56 s the byte spans), verifies the
MAC with it, and accepts only FVs newer than the last accepted one and within
``window_s`` of its clock: a replayed frame, or one recorded and sent later, is refused.

Keys are 16 or more bytes, given as hex text in a file or the ``EHFDI_INJECT_KEY``
environment variable; never on a command line (visible to every user in ``ps``).
"""

import hashlib
import hmac
import os
import time
from collections.abc import Callable
from pathlib import Path

FRESHNESS_UNIT_S = 0.01
KEY_ENV = "EHFDI_INJECT_KEY"
MIN_KEY_BYTES = 16


class InjectKeyError(OSError):
    """A key file or variable that does not hold a usable key (an OSError: the CLI reports
    it as one line, exit 2)."""


def parse_key(text: str, source: str) -> bytes:
    """A key from hex text (whitespace ignored)."""
    try:
        key = bytes.fromhex("".join(text.split()))
    except ValueError:
        raise InjectKeyError(f"{source}: the key must be hex text") from None
    if len(key) < MIN_KEY_BYTES:
        raise InjectKeyError(f"{source}: the key has {len(key)} bytes, at least {MIN_KEY_BYTES} needed")
    return key


def load_key(path: str | Path | None = None, env: dict[str, str] | None = None) -> bytes | None:
    """The key from ``path`` if given, else from $EHFDI_INJECT_KEY, else None."""
    if path is not None:
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as exc:
            raise InjectKeyError(f"{p}: cannot read the key file: {exc.strerror}") from None
        return parse_key(text, str(p))
    value = (os.environ if env is None else env).get(KEY_ENV)
    return parse_key(value, f"${KEY_ENV}") if value else None


def freshness_value(clock: Callable[[], float] = time.time) -> int:
    return int(clock() / FRESHNESS_UNIT_S)


def mac24(key: bytes, frame_id: int, payload: bytes, fv: int) -> int:
    """The truncated MAC of a FAULT_INJECT payload (its bytes 0..4) and full FV."""
    msg = frame_id.to_bytes(2, "big") + bytes(payload[:5]) + fv.to_bytes(8, "big")
    return int.from_bytes(hmac.new(key, msg, hashlib.sha256).digest()[:3], "big")


class FreshnessCheck:
    """Receiver side: rebuild FV from its low byte, accept each FV once and in order."""

    def __init__(self, window_s: float = 1.0, clock: Callable[[], float] = time.time) -> None:
        self.window = window_s / FRESHNESS_UNIT_S
        self.clock = clock
        self.last: int | None = None

    def rebuild(self, low: int) -> int:
        """The FV with low byte ``low`` nearest to the receiver's clock."""
        now = freshness_value(self.clock)
        fv = (now & ~0xFF) | low
        if fv - now > 128:
            fv -= 256
        elif now - fv > 128:
            fv += 256
        return fv

    def fresh(self, fv: int) -> bool:
        """Newer than the last accepted FV and within the window of the clock."""
        now = freshness_value(self.clock)
        return abs(fv - now) <= self.window and (self.last is None or fv > self.last)

    def accept(self, fv: int) -> None:
        self.last = fv
