"""AUTOSAR E2E profile 2 for the ehfdi CAN contract (pure, no I/O, no DBC access).

Frame layout of every protected message (see ``dbc/ehfdi.dbc``):

* byte 0: ``Crc`` = CRC-8/AUTOSAR (polynomial 0x2F, init 0xFF, xorout 0xFF, not
  reflected) over bytes ``1 .. n-1`` of the frame followed by one data-ID byte;
* byte 1, low nibble: ``Counter``, the 4-bit alive counter (0..15, wraps 15 -> 0).

As in true profile 2 the data ID is not constant: every protected message has a
DataIDList of 16 bytes, and the data ID of a frame is ``DATA_IDS[name][counter]``.

Data-ID derivation (deterministic, documented, checked by ``tests/dbc/test_e2e.py``)::

    v = frame_id * 16 + k                       # k = counter, 0..15
    DATA_IDS[name][k] = crc8_autosar(v.to_bytes(2, "little"))

Because a CRC is affine in its last input bytes, the 16 data IDs of one message are
pairwise distinct for any frame ID, and for the frame IDs of this contract the data IDs
of two different messages differ for every counter value (a frame whose identifier was
corrupted into another protected identifier fails its CRC check).
"""

from enum import Enum
from types import MappingProxyType
from typing import Final

__all__ = [
    "COUNTER_MODULO",
    "DATA_IDS",
    "E2E_FRAME_IDS",
    "CounterRx",
    "CounterTx",
    "E2EStatus",
    "crc8_autosar",
    "crc8_autosar_profile2",
    "derive_data_ids",
]

COUNTER_MODULO: Final = 16
"""The alive counter is 4 bits wide: 0..15, then 0 again."""

_POLY: Final = 0x2F
_INIT: Final = 0xFF
_XOR_OUT: Final = 0xFF


def _make_table(poly: int) -> tuple[int, ...]:
    """Return the 256-entry lookup table of a non-reflected CRC-8 with ``poly``."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_TABLE: Final = _make_table(_POLY)


def crc8_autosar(data: bytes | bytearray | memoryview) -> int:
    """Return CRC-8/AUTOSAR (poly 0x2F, init 0xFF, xorout 0xFF) of ``data``."""
    table = _TABLE
    crc = _INIT
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ _XOR_OUT


def crc8_autosar_profile2(payload: bytes | bytearray | memoryview, data_id: int) -> int:
    """Return the profile-2 CRC of a frame: CRC-8/AUTOSAR over ``payload[1:]`` + ``data_id``.

    Byte 0 of ``payload`` (the CRC slot) is ignored, so the result does not depend on
    what is in it. Equal to ``cantools.autosar.end_to_end.compute_profile2_crc(payload,
    data_id)`` for every payload of 2 bytes or more (cantools returns ``None`` for
    shorter ones; this function computes them the same way). About 1 us for 8 bytes.

    Raises ``ValueError`` if ``data_id`` is not a byte (0..255).
    """
    if not 0 <= data_id <= 0xFF:
        raise ValueError(f"data_id must be 0..255, got {data_id}")
    table = _TABLE
    crc = _INIT
    for byte in payload[1:]:
        crc = table[crc ^ byte]
    return table[crc ^ data_id] ^ _XOR_OUT


E2E_FRAME_IDS: Final = MappingProxyType(
    {
        "FAULT_STATUS": 0x090,
        "SENSOR_DATA": 0x181,
        "VALVE_CMD": 0x201,
        "MACHINE_STATUS": 0x210,
        "SUPPLY_DATA": 0x281,
        "FAULT_ESTIMATE": 0x290,
        "FAULT_CONFIDENCE": 0x490,
        "NODE_STATUS": 0x701,
        "SERVICE_STATUS": 0x710,
    }
)
"""Frame IDs (11-bit) of the E2E-protected messages; must match ``ehfdi.dbc``."""


def derive_data_ids(frame_id: int) -> tuple[int, ...]:
    """Return the 16-entry DataIDList of the message with ``frame_id`` (see module doc)."""
    return tuple(
        crc8_autosar((frame_id * COUNTER_MODULO + k).to_bytes(2, "little"))
        for k in range(COUNTER_MODULO)
    )


DATA_IDS: Final[MappingProxyType[str, tuple[int, ...]]] = MappingProxyType(
    {name: derive_data_ids(frame_id) for name, frame_id in E2E_FRAME_IDS.items()}
)
"""Message name -> its 16 data IDs; the data ID of a frame is ``DATA_IDS[name][counter]``."""


class CounterTx:
    """Sender side alive counter of one message: 0, 1, ..., 15, 0, 1, ...

    Use one instance per transmitted message.
    """

    __slots__ = ("_next",)

    def __init__(self, start: int = 0) -> None:
        """Start the sequence at ``start`` (0..15)."""
        if not 0 <= start < COUNTER_MODULO:
            raise ValueError(f"start must be 0..15, got {start}")
        self._next = start

    @property
    def peek(self) -> int:
        """The counter that the next call of :meth:`next` returns, without advancing."""
        return self._next

    def next(self) -> int:
        """Return the counter for the frame about to be sent and advance (15 -> 0)."""
        value = self._next
        self._next = (value + 1) & 0x0F
        return value


class E2EStatus(Enum):
    """Result of :meth:`CounterRx.check` for one received frame (profile 2 style)."""

    INITIAL = "initial"
    """First frame after construction or reset(): accepted, the receiver synchronises."""
    OK = "ok"
    """Counter advanced by exactly 1: accepted."""
    OK_SOME_LOST = "ok_some_lost"
    """Counter advanced by 2..max_delta: accepted, ``delta - 1`` frames were lost."""
    REPEATED = "repeated"
    """Same counter as the last accepted frame: reject (duplicate)."""
    WRONG_SEQUENCE = "wrong_sequence"
    """Counter advanced by more than max_delta: reject; the receiver resynchronises."""

    @property
    def accepted(self) -> bool:
        """True when a frame with this status should be used."""
        return self is not E2EStatus.REPEATED and self is not E2EStatus.WRONG_SEQUENCE


#: counter deltas (mod 16) from here on are taken as frames older than the reference
BEHIND: Final = 8


class CounterRx:
    """Receiver side alive-counter check of one message.

    ``delta = (counter - last) mod 16`` decides the status: 0 -> REPEATED, 1 -> OK,
    2..max_delta -> OK_SOME_LOST, above -> WRONG_SEQUENCE. The first frame after
    construction or :meth:`reset` is INITIAL. A WRONG_SEQUENCE frame ahead of the reference
    (delta max_delta+1..7) is rejected but its counter becomes the reference, so the next
    consecutive frame is OK again (one frame lost to the resynchronisation). REPEATED
    frames leave the reference unchanged.

    A counter "behind" the reference (delta > max_delta and >= BEHIND = 8, i.e. up to 8
    frames old: a delayed, reordered or replayed frame) is WRONG_SEQUENCE too but does NOT
    become the reference. A genuine loss of 8..15 frames looks the same; the receivers here time out
    long before that (5 ms sensor timeout, 10 ms watchdog) and reset.

    A receiver must call :meth:`reset` when its reception timeout for the message expires
    (after a long silence any counter value is plausible, and without the reset the first
    frame after the gap would be rejected as REPEATED or WRONG_SEQUENCE).
    """

    __slots__ = ("_last", "_max_delta")

    def __init__(self, max_delta: int = 3) -> None:
        """Accept counter jumps up to ``max_delta`` (1..15, frames lost = delta - 1)."""
        if not 1 <= max_delta < COUNTER_MODULO:
            raise ValueError(f"max_delta must be 1..15, got {max_delta}")
        self._max_delta = max_delta
        self._last: int | None = None

    @property
    def max_delta(self) -> int:
        """Largest accepted counter increment."""
        return self._max_delta

    @property
    def last(self) -> int | None:
        """Counter of the reference frame, ``None`` when not synchronised."""
        return self._last

    def reset(self) -> None:
        """Forget the reference: the next frame is INITIAL (call after a timeout)."""
        self._last = None

    def check(self, counter: int) -> E2EStatus:
        """Classify a received ``counter`` (0..15) and update the reference."""
        if not 0 <= counter < COUNTER_MODULO:
            raise ValueError(f"counter must be 0..15, got {counter}")
        last = self._last
        if last is None:
            self._last = counter
            return E2EStatus.INITIAL
        delta = (counter - last) & 0x0F
        if delta == 0:
            return E2EStatus.REPEATED
        if delta <= self._max_delta:
            self._last = counter
            return E2EStatus.OK if delta == 1 else E2EStatus.OK_SOME_LOST
        if delta < BEHIND:
            self._last = counter  # resynchronise on it
        # else older than the reference: a delayed, reordered or replayed frame. It must not
        # become the reference (the next fresh frame would then look like a loss, and a
        # receiver counting lost periods would jump ahead)
        return E2EStatus.WRONG_SEQUENCE
