"""The signal table of the contract: each DBC signal's range and scaling, the layouts the
codec's hand-written fast paths assume (checked against the DBC), and the conversions of
reject counters. Used by ``dbc/codec.py``; the rules are in its module docstring.
"""

import math
import operator
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from typing import Final, Self, TypeAlias, TypeVar

from cantools.database.can import Message as DbcMessage
from cantools.database.can import Signal as DbcSignal

from .messages import (
    RejectCounts,
)


class EncodeRangeError(ValueError):
    """A value given to :meth:`Codec.encode` cannot be put on the wire.

    Raised when a value is NaN or infinite, when its count ``round(value / scale)``
    lies outside the DBC range of the signal, when an enumeration value is not in the
    signal's VAL_ table, or when a counter is not 0..15. Also raised for a
    ``FaultInject.magnitude`` that is None for a kind with a magnitude signal, or not
    None for a kind without one.
    """


# --- per-signal limits and scaling -------------------------------------------------

FLOAT32: Final = struct.Struct("<f")
RawValue: TypeAlias = int | float
RawSignals: TypeAlias = Mapping[str, RawValue]


def reciprocal(scale: float) -> float | None:
    """Return 1/scale when it is an integer (decimal or binary fractional scales)."""
    if scale >= 1:
        return None
    inverse = round(1 / scale)
    return float(inverse) if inverse and abs(inverse * scale - 1) < 1e-12 else None


def count_limits(signal: DbcSignal) -> tuple[int, int]:
    """Return the DBC range of an integer signal in counts, clipped to its bit width."""
    bits_lo = -(1 << (signal.length - 1)) if signal.is_signed else 0
    bits_hi = (1 << (signal.length - 1)) - 1 if signal.is_signed else (1 << signal.length) - 1
    lo = bits_lo if signal.minimum is None else math.ceil(signal.minimum / signal.scale - 1e-6)
    hi = bits_hi if signal.maximum is None else math.floor(signal.maximum / signal.scale + 1e-6)
    return max(lo, bits_lo), min(hi, bits_hi)


@dataclass(frozen=True, slots=True)
class SignalSpec:
    """Range and scaling of one DBC signal (offsets are 0 throughout the contract)."""

    qualname: str
    lo: RawValue
    hi: RawValue
    scale: float
    reciprocal: float | None
    is_float: bool
    choices: frozenset[int] | None

    @classmethod
    def of(cls, message: str, signal: DbcSignal) -> Self:
        """Build the limits of ``signal`` of ``message`` from the DBC."""
        if signal.offset != 0:
            raise ValueError(f"{message}.{signal.name}: offsets are not supported")
        choices = frozenset(int(k) for k in signal.choices) if signal.choices else None
        lo: RawValue
        hi: RawValue
        if signal.is_float:
            lo = -math.inf if signal.minimum is None else signal.minimum
            hi = math.inf if signal.maximum is None else signal.maximum
        else:
            lo, hi = count_limits(signal)
        return cls(
            f"{message}.{signal.name}", lo, hi, signal.scale, reciprocal(signal.scale),
            signal.is_float, choices,
        )

    def error(self, value: object) -> EncodeRangeError:
        """Return the EncodeRangeError for ``value`` of this signal."""
        allowed = f" (VAL_ {sorted(self.choices)})" if self.choices else ""
        lo, hi = self.physical(self.lo), self.physical(self.hi)
        return EncodeRangeError(f"{self.qualname}={value!r} outside [{lo}, {hi}]{allowed}")

    def to_raw(self, value: float) -> RawValue:
        """Return the wire count of physical ``value`` or raise EncodeRangeError."""
        if self.is_float:
            return self._float_raw(value)
        if self.scale == 1 and isinstance(value, int):
            count = operator.index(value)
        else:
            quotient = value / self.scale
            if not self.lo - 0.5 <= quotient <= self.hi + 0.5:
                raise self.error(value)
            count = round(quotient)
        if not self.lo <= count <= self.hi or (
            self.choices is not None and count not in self.choices
        ):
            raise self.error(value)
        return count

    def _float_raw(self, value: float) -> float:
        """Check a float32 signal value (also after rounding to float32)."""
        if not self.lo <= value <= self.hi:
            raise self.error(value)
        single: float = FLOAT32.unpack(FLOAT32.pack(value))[0]
        if not self.lo <= single <= self.hi:
            raise self.error(value)
        return single

    def check_raw(self, raw: RawValue) -> bool:
        """True when a decoded wire value is inside the DBC range (and VAL_ table)."""
        if not self.lo <= raw <= self.hi:
            return False
        return self.choices is None or raw in self.choices

    def physical(self, raw: RawValue) -> float:
        """Return the physical value of wire value ``raw`` (see module doc: no noise)."""
        if self.reciprocal is not None:
            return raw / self.reciprocal
        return float(raw * self.scale)


EnumT = TypeVar("EnumT", bound=IntEnum)

# Fast-path layouts: (signal, start bit, length, signed, scale); checked against the DBC.
FAST_LAYOUTS: Final = {
    "SENSOR_DATA": (
        ("Crc", 0, 8, False, 1), ("Counter", 8, 4, False, 1), ("NodeState", 12, 3, False, 1),
        ("ReferenceMark", 15, 1, False, 1),
        ("Position", 16, 20, True, 1e-06), ("P1", 36, 14, False, 1000),
        ("P2", 50, 14, False, 1000),
    ),
    "VALVE_CMD": (
        ("Crc", 0, 8, False, 1), ("Counter", 8, 4, False, 1), ("SensorCounter", 12, 4, False, 1),
        ("ControlWord", 16, 4, False, 1), ("SpoolSetpoint", 24, 16, True, 2**-14),
    ),
}


#: layouts of earlier contract versions the fast path reads the same: SENSOR_DATA before
#: an earlier layout had NodeState over bits 12-15 (its values 0-7 leave bit 15, now
#: ReferenceMark, at 0), so logs recorded with that DBC decode unchanged
EARLIER_LAYOUTS: Final = {
    "SENSOR_DATA": ((
        ("Crc", 0, 8, False, 1), ("Counter", 8, 4, False, 1), ("NodeState", 12, 4, False, 1),
        ("Position", 16, 20, True, 1e-06), ("P1", 36, 14, False, 1000),
        ("P2", 50, 14, False, 1000),
    ),),
}


def check_fast_layout(message: DbcMessage) -> None:
    """Raise ValueError if the DBC layout differs from what the fast path assumes."""
    layout = tuple(
        (s.name, s.start, s.length, s.is_signed, s.scale)
        for s in sorted(message.signals, key=lambda s: s.start)
    )
    expected = FAST_LAYOUTS[message.name]
    if (layout != expected and layout not in EARLIER_LAYOUTS.get(message.name, ())) or any(
            s.byte_order != "little_endian" for s in message.signals):
        raise ValueError(f"{message.name}: DBC layout {layout} != fast path {expected}")


def enum_table(enum: type[EnumT], sig: SignalSpec) -> tuple[EnumT | None, ...]:
    """Return raw 0..15 -> enum member, None where the DBC rejects the raw value."""
    return tuple(enum(raw) if sig.check_raw(raw) else None for raw in range(16))


def unsigned_field(name: str, value: int, bits: int) -> int:
    """Return ``value`` if it fits in ``bits`` unsigned bits, else raise EncodeRangeError."""
    if not 0 <= value < 1 << bits:
        raise EncodeRangeError(f"{name}={value!r} outside [0, {(1 << bits) - 1}]")
    return value


def fast_count(sig: SignalSpec, value: float) -> int:
    """``round(value / scale)`` checked against the signal's count range."""
    quotient = value / sig.scale
    if not sig.lo - 0.5 <= quotient <= sig.hi + 0.5:
        raise sig.error(value)
    count = round(quotient)
    if not sig.lo <= count <= sig.hi:
        raise sig.error(value)
    return count


REJECT_SIGNALS: Final = (
    ("RejectedCrc", "crc"), ("RejectedCounter", "counter"), ("RejectedLength", "length"),
    ("RejectedRange", "range"), ("RejectedOther", "other"),
)


def reject_count_values(counts: RejectCounts) -> dict[str, float]:
    """Reject counters for the wire: modulo 256; negative counts raise EncodeRangeError."""
    values: dict[str, float] = {}
    for signal, field in REJECT_SIGNALS:
        count = operator.index(getattr(counts, field))
        if count < 0:
            raise EncodeRangeError(f"RejectCounts.{field}={count} is negative")
        values[signal] = count % 256
    return values


def reject_counts_from_raw(r: RawSignals) -> RejectCounts:
    """RejectCounts from decoded raw values (each modulo 256)."""
    return RejectCounts(**{field: int(r[signal]) for signal, field in REJECT_SIGNALS})
