"""Thin typed codec of the ehfdi CAN contract (``dbc/ehfdi.dbc``), used by both nodes.

* Messages are frozen dataclasses with SI units in their field names; enumerations are
  ``IntEnum`` classes named after the DBC's VAL_ tables (``ENUM_SIGNALS`` says which).
* :meth:`Codec.encode` turns a message into ``(arbitration_id, payload)``; for E2E
  protected messages the caller sets ``counter`` and the codec computes the profile-2 CRC
  with the data ID of that counter (:data:`dbc.e2e.DATA_IDS`).
* :meth:`Codec.decode` is stateless and never raises; it returns a message or a
  :class:`Rejected`. :class:`Receiver` adds the alive-counter check and reject counters.

Scaling rules (identical to cantools for encoding):

* encode: ``count = round(value / scale)`` (Python's round half to even). A value is in
  range when its count lies inside the DBC range ``[min / scale, max / scale]`` and,
  for enumerations, is a VAL_ entry; otherwise :class:`EncodeRangeError`. So a value
  less than half a count beyond a limit is accepted as the limit, and NaN and infinities
  always raise. Encoding succeeds exactly when decoding the frame would accept it.
* decode: the value is the double nearest to ``count * scale`` computed in decimal, so
  no ``0.1 + 0.2`` noise: for a scale below 1 whose reciprocal is an integer (1e-6,
  1e-3, 2**-14, ...) ``count / reciprocal`` (correctly rounded), otherwise
  ``count * scale`` (exact for integer scales). E.g. 123456 counts of 1 um decode to
  exactly ``0.123456``; cantools' ``count * 1e-06`` gives ``0.12345600000000001``
  for some counts (it differs by at most one ulp). Float32 signals decode to the
  float32 value as a Python float.

Wire-level rejections (``Rejected.reason``), checked in this order by ``decode``:
error frame -> OTHER; extended (29-bit) id or id not in the DBC -> UNKNOWN_ID; remote
frame -> OTHER; ``len(data)`` not the DBC length -> LENGTH; bad CRC -> CRC; a signal
outside its DBC range, a non-finite float, an undefined enumeration value -> RANGE.
Unused bits are ignored. ``Receiver`` adds COUNTER (and OTHER for known ids it does not
accept).
"""

import math
import operator
import struct
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from enum import IntEnum
from functools import lru_cache
from pathlib import Path
from types import MappingProxyType
from typing import Final, NamedTuple, Self, TypeAlias, TypeVar

import cantools
from cantools.database.can import Database, EncodeError
from cantools.database.can import Message as DbcMessage
from cantools.database.can import Signal as DbcSignal

from .e2e import DATA_IDS, CounterRx, E2EStatus, crc8_autosar_profile2

__all__ = [
    "DBC_PATH",
    "ENUM_SIGNALS",
    "MESSAGE_NAMES",
    "AccommodationState",
    "Buffer",
    "Codec",
    "CommFault",
    "ControlWord",
    "ControllerKind",
    "Decoded",
    "DetectedClass",
    "EncodeRangeError",
    "FaultEstimate",
    "FaultInject",
    "FaultInjectAck",
    "FaultKind",
    "FaultReaction",
    "FaultStatus",
    "InjectAction",
    "InjectResult",
    "IsolatedFault",
    "Message",
    "NodeState",
    "NodeStatus",
    "Receiver",
    "RejectCounts",
    "RejectReason",
    "Rejected",
    "SensorData",
    "ServiceState",
    "ServiceStatus",
    "ValveCommand",
    "load_database",
]

DBC_PATH: Final = Path(__file__).with_name("ehfdi.dbc")
"""The contract's DBC file, next to this module."""

Buffer: TypeAlias = bytes | bytearray | memoryview
"""What ``decode``/``receive`` accept as frame data (python-can gives a bytearray)."""


@lru_cache(maxsize=4)
def load_database(path: str | Path | None = None) -> Database:
    """Load (once per path, cached) a DBC with cantools ``strict=True``; default DBC_PATH."""
    db = cantools.database.load_file(DBC_PATH if path is None else path, strict=True)
    if not isinstance(db, Database):
        raise TypeError(f"{path} is not a CAN database")
    return db


class EncodeRangeError(ValueError):
    """A value given to :meth:`Codec.encode` cannot be put on the wire.

    Raised when a value is NaN or infinite, when its count ``round(value / scale)``
    lies outside the DBC range of the signal, when an enumeration value is not in the
    signal's VAL_ table, or when a counter is not 0..15. Also raised for a
    ``FaultInject.magnitude`` that is None for a kind with a magnitude signal, or not
    None for a kind without one.
    """


# --- enumerations (must equal the DBC's VAL_ tables, see ENUM_SIGNALS) -------------


class NodeState(IntEnum):
    """CiA 408-style device state of the valve node (SENSOR_DATA, NODE_STATUS)."""

    NOT_READY = 0
    INIT = 1
    DISABLED = 2
    HOLD = 3
    ACTIVE = 4
    FAULT_REACTION = 5
    FAULT_HOLD = 6
    FAULT_DISABLED = 7


class ControlWord(IntEnum):
    """State request of the service to the node (VALVE_CMD)."""

    DISABLE = 0
    HOLD = 1
    ACTIVE = 2
    RESET_FAULT = 3


class FaultReaction(IntEnum):
    """Fault reaction in force on the node (NODE_STATUS)."""

    NONE = 0
    COMMAND_TIMEOUT_CENTRE = 1
    INVALID_COMMAND_CENTRE = 2


class ServiceState(IntEnum):
    """State of the supervisory service (SERVICE_STATUS)."""

    INIT = 0
    RUNNING = 1
    SAFE_STATE = 2
    STOPPING = 3


class CommFault(IntEnum):
    """Communication health seen by the service (SERVICE_STATUS)."""

    OK = 0
    DEGRADED = 1
    TIMEOUT = 2


class ControllerKind(IntEnum):
    """Position controller in use by the service (SERVICE_STATUS.Controller)."""

    ARC = 0
    PID = 1
    P = 2


class DetectedClass(IntEnum):
    """Class of the detected fault (FAULT_STATUS)."""

    NONE = 0
    LEAKAGE = 1
    CONTAMINATION = 2
    EXTERNAL_LEAKAGE = 3
    SENSOR = 4
    VALVE = 5
    UNKNOWN = 6
    COMMUNICATION = 7


class IsolatedFault(IntEnum):
    """Isolated fault (FAULT_STATUS, FAULT_ESTIMATE)."""

    NONE = 0
    INTERNAL_LEAKAGE = 1
    CONTAMINATION_AIR = 2
    CONTAMINATION_WATER = 3
    EXTERNAL_LEAKAGE_1 = 4
    EXTERNAL_LEAKAGE_2 = 5
    P1_SENSOR_BIAS = 6
    P2_SENSOR_BIAS = 7
    POSITION_SENSOR_DRIFT = 8
    P1_SENSOR_STUCK = 9
    P2_SENSOR_STUCK = 10
    POSITION_SENSOR_BIAS = 11
    POSITION_SENSOR_STUCK = 12
    VALVE_GAIN_LOSS = 13
    UNKNOWN = 14


class AccommodationState(IntEnum):
    """Fault accommodation of the service (FAULT_STATUS.Accommodation)."""

    OFF = 0
    ACTIVE = 1
    SAFE_STOP = 2


class FaultKind(IntEnum):
    """Injectable fault of the simulated node (FAULT_INJECT, FAULT_INJECT_ACK).

    Bit ``k`` of ``FaultInjectAck.active_faults`` is kind ``k``.
    """

    INTERNAL_LEAKAGE = 1
    BULK_MODULUS = 2
    EXTERNAL_LEAKAGE_1 = 3
    EXTERNAL_LEAKAGE_2 = 4
    P1_BIAS = 5
    P2_BIAS = 6
    POSITION_DRIFT = 7
    P1_STUCK = 8
    P2_STUCK = 9
    POSITION_BIAS = 10
    POSITION_STUCK = 11
    VALVE_GAIN = 12


class InjectAction(IntEnum):
    """What a FAULT_INJECT request asks for."""

    INJECT = 0
    CLEAR = 1
    CLEAR_ALL = 2


class InjectResult(IntEnum):
    """Outcome of a fault injection request (FAULT_INJECT_ACK.Result)."""

    ACCEPTED = 0
    INJECTION_DISABLED = 1
    UNKNOWN_KIND = 2
    BAD_MAGNITUDE = 3
    BAD_MAC = 4
    STALE_FRESHNESS = 5
    WRONG_SENDER = 6


class RejectReason(IntEnum):
    """Why a received frame was rejected (not a DBC table)."""

    UNKNOWN_ID = 0
    LENGTH = 1
    CRC = 2
    COUNTER = 3
    RANGE = 4
    OTHER = 5


ENUM_SIGNALS: Final[Mapping[type[IntEnum], tuple[tuple[str, str], ...]]] = MappingProxyType(
    {
        NodeState: (("SENSOR_DATA", "NodeState"), ("NODE_STATUS", "State")),
        ControlWord: (("VALVE_CMD", "ControlWord"),),
        FaultReaction: (("NODE_STATUS", "FaultReaction"),),
        ServiceState: (("SERVICE_STATUS", "State"),),
        CommFault: (("SERVICE_STATUS", "CommFault"),),
        ControllerKind: (("SERVICE_STATUS", "Controller"),),
        DetectedClass: (("FAULT_STATUS", "DetectedClass"),),
        IsolatedFault: (("FAULT_STATUS", "IsolatedFault"), ("FAULT_ESTIMATE", "IsolatedFault")),
        AccommodationState: (("FAULT_STATUS", "Accommodation"),),
        FaultKind: (("FAULT_INJECT", "FaultKind"), ("FAULT_INJECT_ACK", "FaultKind")),
        InjectAction: (("FAULT_INJECT", "Action"), ("FAULT_INJECT_ACK", "Action")),
        InjectResult: (("FAULT_INJECT_ACK", "Result"),),
    }
)
"""Enumeration -> the (message, signal) pairs whose VAL_ table it mirrors."""


# --- messages ----------------------------------------------------------------------


class SensorData(NamedTuple):
    """SENSOR_DATA (0x181, node -> service, every 1 ms), E2E protected.

    ``position_m``: rod position x_L [m], 0 at mid-stroke, +-0.12, resolution 1 um.
    ``p1_pa``/``p2_pa``: head/rod chamber gauge pressure [Pa], 0..10 MPa, resolution 1 kPa.
    (A NamedTuple like ValveCommand, the two per-sample messages: as immutable as a
    frozen dataclass and built several times faster.)
    """

    counter: int
    node_state: NodeState
    position_m: float
    p1_pa: float
    p2_pa: float


class ValveCommand(NamedTuple):
    """VALVE_CMD (0x201, service -> node, one per sensor frame), E2E protected.

    ``sensor_counter``: counter of the SENSOR_DATA frame answered (lockstep pairing).
    ``spool_setpoint``: normalised valve command u in [-1, 1] [1], resolution 2**-14;
    positive opens P->A (chamber 1).
    """

    counter: int
    sensor_counter: int
    control_word: ControlWord
    spool_setpoint: float


@dataclass(frozen=True, slots=True)
class RejectCounts:
    """Rejected received frames by reason (full counts; on the wire modulo 256).

    Mapping from :class:`RejectReason`: CRC -> crc, COUNTER -> counter, LENGTH ->
    length, RANGE -> range, UNKNOWN_ID and OTHER -> other.
    """

    crc: int = 0
    counter: int = 0
    length: int = 0
    range: int = 0
    other: int = 0

    @classmethod
    def from_reasons(cls, counts: Mapping[RejectReason, int]) -> Self:
        """Fold per-reason counts into the five wire counters (see class doc)."""
        return cls(
            crc=counts.get(RejectReason.CRC, 0),
            counter=counts.get(RejectReason.COUNTER, 0),
            length=counts.get(RejectReason.LENGTH, 0),
            range=counts.get(RejectReason.RANGE, 0),
            other=counts.get(RejectReason.UNKNOWN_ID, 0) + counts.get(RejectReason.OTHER, 0),
        )


@dataclass(frozen=True, slots=True)
class NodeStatus:
    """NODE_STATUS (0x701, node heartbeat, every 50 ms), E2E protected.

    ``rejected``: the node's reject counters (decoded values are modulo 256).
    """

    counter: int
    state: NodeState
    fault_reaction: FaultReaction
    injection_enabled: bool
    lockstep: bool
    rejected: RejectCounts


@dataclass(frozen=True, slots=True)
class ServiceStatus:
    """SERVICE_STATUS (0x710, service heartbeat, every 50 ms), E2E protected."""

    counter: int
    state: ServiceState
    comm_fault: CommFault
    controller: ControllerKind
    rejected: RejectCounts


@dataclass(frozen=True, slots=True)
class FaultStatus:
    """FAULT_STATUS (0x090, service, every 100 ms and on change), E2E protected.

    ``detection_time_s``: service time of the first alarm of the current fault [s],
    0 when none; 0..4294967.295 s, resolution 1 ms.
    """

    counter: int
    detected_class: DetectedClass
    isolated_fault: IsolatedFault
    accommodation: AccommodationState
    alarm: bool
    detection_time_s: float


@dataclass(frozen=True, slots=True)
class FaultEstimate:
    """FAULT_ESTIMATE (0x290, service, every 100 ms), E2E protected.

    ``size_estimate``: IEEE float32, in the unit of the isolated fault: m^3/(s*Pa) for
    leakage coefficients, Pa for bulk modulus and pressure biases, m/s for position
    drift, m for position bias, 1 for the valve gain factor.
    """

    counter: int
    isolated_fault: IsolatedFault
    size_estimate: float


@dataclass(frozen=True, slots=True)
class FaultInject:
    """FAULT_INJECT (0x6E1, tool -> simulated node, event), SecOC-style, no E2E.

    ``ramp_s``: 0 = step, else linear ramp time [s], 0..31.5, resolution 0.5 s.
    ``magnitude``: value of the kind's multiplexed signal, in its unit (leakage
    m^3/(s*Pa), bulk modulus Pa, pressure bias Pa, position drift m/s, position bias m,
    valve gain 1); ``None`` exactly for kinds without one (P1_STUCK, P2_STUCK,
    POSITION_STUCK). CLEAR requests still carry an in-range magnitude (the node ignores
    it), see :meth:`Codec.magnitude_range`.
    ``freshness``: 0..255; ``mac``: 24-bit truncated MAC over bytes 0..4.
    """

    kind: FaultKind
    action: InjectAction
    ramp_s: float
    magnitude: float | None
    freshness: int
    mac: int


@dataclass(frozen=True, slots=True)
class FaultInjectAck:
    """FAULT_INJECT_ACK (0x6E2, node -> tool, event), no E2E.

    ``active_faults``: bit k set when fault kind k is active.
    """

    kind: FaultKind
    action: InjectAction
    result: InjectResult
    freshness: int
    active_faults: int


Message: TypeAlias = (
    SensorData
    | ValveCommand
    | NodeStatus
    | ServiceStatus
    | FaultStatus
    | FaultEstimate
    | FaultInject
    | FaultInjectAck
)
"""Any message of the contract (what :meth:`Codec.encode` takes)."""

Decoded: TypeAlias = Message
"""A successfully decoded frame (what :meth:`Codec.decode` returns unless rejected)."""

MESSAGE_NAMES: Final[Mapping[type[Message], str]] = MappingProxyType(
    {
        SensorData: "SENSOR_DATA",
        ValveCommand: "VALVE_CMD",
        NodeStatus: "NODE_STATUS",
        ServiceStatus: "SERVICE_STATUS",
        FaultStatus: "FAULT_STATUS",
        FaultEstimate: "FAULT_ESTIMATE",
        FaultInject: "FAULT_INJECT",
        FaultInjectAck: "FAULT_INJECT_ACK",
    }
)
"""Dataclass -> DBC message name."""


@dataclass(frozen=True, slots=True)
class Rejected:
    """A received frame that was not accepted; ``detail`` is for logs only."""

    reason: RejectReason
    arbitration_id: int
    detail: str


# --- per-signal limits and scaling -------------------------------------------------

_F32: Final = struct.Struct("<f")
RawValue: TypeAlias = int | float
RawSignals: TypeAlias = Mapping[str, RawValue]


def _reciprocal(scale: float) -> float | None:
    """Return 1/scale when it is an integer (decimal or binary fractional scales)."""
    if scale >= 1:
        return None
    inverse = round(1 / scale)
    return float(inverse) if inverse and abs(inverse * scale - 1) < 1e-12 else None


def _count_limits(signal: DbcSignal) -> tuple[int, int]:
    """Return the DBC range of an integer signal in counts, clipped to its bit width."""
    bits_lo = -(1 << (signal.length - 1)) if signal.is_signed else 0
    bits_hi = (1 << (signal.length - 1)) - 1 if signal.is_signed else (1 << signal.length) - 1
    lo = bits_lo if signal.minimum is None else math.ceil(signal.minimum / signal.scale - 1e-6)
    hi = bits_hi if signal.maximum is None else math.floor(signal.maximum / signal.scale + 1e-6)
    return max(lo, bits_lo), min(hi, bits_hi)


@dataclass(frozen=True, slots=True)
class _Sig:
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
            lo, hi = _count_limits(signal)
        return cls(
            f"{message}.{signal.name}", lo, hi, signal.scale, _reciprocal(signal.scale),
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
        single: float = _F32.unpack(_F32.pack(value))[0]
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


_E = TypeVar("_E", bound=IntEnum)

# --- the codec ---------------------------------------------------------------------

_Decoder: TypeAlias = Callable[[int, Buffer], Decoded | Rejected]
_Builder: TypeAlias = Callable[[RawSignals], Message]


@dataclass(frozen=True, slots=True)
class _Entry:
    """What decode needs to know about one arbitration id."""

    name: str
    length: int
    decode: _Decoder


# Fast-path layouts: (signal, start bit, length, signed, scale); checked against the DBC.
_FAST_LAYOUTS: Final = {
    "SENSOR_DATA": (
        ("Crc", 0, 8, False, 1), ("Counter", 8, 4, False, 1), ("NodeState", 12, 4, False, 1),
        ("Position", 16, 20, True, 1e-06), ("P1", 36, 14, False, 1000),
        ("P2", 50, 14, False, 1000),
    ),
    "VALVE_CMD": (
        ("Crc", 0, 8, False, 1), ("Counter", 8, 4, False, 1), ("SensorCounter", 12, 4, False, 1),
        ("ControlWord", 16, 4, False, 1), ("SpoolSetpoint", 24, 16, True, 2**-14),
    ),
}


def _check_fast_layout(message: DbcMessage) -> None:
    """Raise ValueError if the DBC layout differs from what the fast path assumes."""
    layout = tuple(
        (s.name, s.start, s.length, s.is_signed, s.scale)
        for s in sorted(message.signals, key=lambda s: s.start)
    )
    expected = _FAST_LAYOUTS[message.name]
    if layout != expected or any(s.byte_order != "little_endian" for s in message.signals):
        raise ValueError(f"{message.name}: DBC layout {layout} != fast path {expected}")


def _enum_table(enum: type[_E], sig: _Sig) -> tuple[_E | None, ...]:
    """Return raw 0..15 -> enum member, None where the DBC rejects the raw value."""
    return tuple(enum(raw) if sig.check_raw(raw) else None for raw in range(16))


def _unsigned(name: str, value: int, bits: int) -> int:
    """Return ``value`` if it fits in ``bits`` unsigned bits, else raise EncodeRangeError."""
    if not 0 <= value < 1 << bits:
        raise EncodeRangeError(f"{name}={value!r} outside [0, {(1 << bits) - 1}]")
    return value


class Codec:
    """Typed encoder/decoder of the ehfdi messages (stateless; one per process is enough).

    ``Codec()`` uses the contract DBC (:func:`load_database`). SENSOR_DATA and VALVE_CMD
    use hand-written bit arithmetic (byte-identical to cantools, a few us); the other
    messages go through cantools (roughly 10-40 us, see ``scripts/bench_codec.py``).
    """

    def __init__(self, database: Database | None = None, *, dbc_text: str | None = None) -> None:
        """Build the codec over ``database`` (default: the contract DBC, strict).

        ``dbc_text``: the DBC source of ``database``, which :attr:`dbc_text` returns (a log
        records it); without it, the contract file's text for the default database and
        cantools' rendering of any other.
        """
        self._db = load_database() if database is None else database
        if dbc_text is None:
            dbc_text = DBC_PATH.read_text() if database is None else database.as_dbc_string()
        self._dbc_text = dbc_text
        self._sigs = {
            (m.name, s.name): _Sig.of(m.name, s) for m in self._db.messages for s in m.signals
        }
        self._e2e = {m.name for m in self._db.messages if m.name in DATA_IDS}
        self._magnitude = self._magnitude_signals()
        self._init_fast_paths()
        self._entries = self._build_entries()

    @classmethod
    def from_dbc_text(cls, dbc_text: str) -> "Codec":
        """A codec over the DBC source ``dbc_text`` (cantools, strict)."""
        db = cantools.database.load_string(dbc_text, "dbc", strict=True)
        if not isinstance(db, Database):
            raise TypeError("the text is not a CAN database")
        return cls(db, dbc_text=dbc_text)

    # public helpers

    @property
    def database(self) -> Database:
        """The cantools database behind the codec."""
        return self._db

    @property
    def dbc_text(self) -> str:
        """The DBC source the codec was built from."""
        return self._dbc_text

    def frame_id(self, name: str) -> int:
        """Return the arbitration id of message ``name`` (KeyError if unknown)."""
        return int(self._db.get_message_by_name(name).frame_id)

    def message_name(self, arbitration_id: int) -> str | None:
        """Return the message name of a standard arbitration id, None if unknown."""
        entry = self._entries.get(arbitration_id)
        return None if entry is None else entry.name

    def is_e2e(self, name: str) -> bool:
        """True when message ``name`` carries Crc and Counter (E2E profile 2)."""
        return name in self._e2e

    def magnitude_range(self, kind: FaultKind) -> tuple[float, float] | None:
        """Return [min, max] of ``FaultInject.magnitude`` for ``kind``, None if it has none."""
        signal = self._magnitude.get(kind)
        if signal is None:
            return None
        sig = self._sigs["FAULT_INJECT", signal]
        return sig.physical(sig.lo), sig.physical(sig.hi)

    def magnitude_signal(self, kind: FaultKind) -> str | None:
        """Return the DBC signal carrying the magnitude of ``kind`` (None for none)."""
        return self._magnitude.get(kind)

    # encode

    def encode(self, msg: Message) -> tuple[int, bytes]:
        """Return ``(arbitration_id, payload)`` of ``msg``; raise EncodeRangeError if invalid.

        For E2E messages ``msg.counter`` (0..15) selects the data ID and the codec puts
        the CRC in byte 0.
        """
        if isinstance(msg, SensorData):
            return self._sensor_id, self._encode_sensor(msg)
        if isinstance(msg, ValveCommand):
            return self._command_id, self._encode_command(msg)
        name, counter, values = self._signal_values(msg)
        return self.frame_id(name), self._encode_generic(name, counter, values)

    def _signal_values(
        self, msg: Message
    ) -> tuple[str, int | None, dict[str, float]]:
        """Return (message name, E2E counter or None, physical signal values) of msg."""
        if isinstance(msg, NodeStatus):
            return "NODE_STATUS", msg.counter, {
                "State": msg.state, "FaultReaction": msg.fault_reaction,
                "InjectionEnabled": int(msg.injection_enabled), "Lockstep": int(msg.lockstep),
                **_rejected_values(msg.rejected),
            }
        if isinstance(msg, ServiceStatus):
            return "SERVICE_STATUS", msg.counter, {
                "State": msg.state, "CommFault": msg.comm_fault,
                "Controller": msg.controller, **_rejected_values(msg.rejected),
            }
        if isinstance(msg, FaultStatus):
            return "FAULT_STATUS", msg.counter, {
                "DetectedClass": msg.detected_class, "IsolatedFault": msg.isolated_fault,
                "Accommodation": msg.accommodation, "Alarm": int(msg.alarm),
                "DetectionTime": msg.detection_time_s,
            }
        if isinstance(msg, FaultEstimate):
            return "FAULT_ESTIMATE", msg.counter, {
                "IsolatedFault": msg.isolated_fault, "SizeEstimate": msg.size_estimate,
            }
        if isinstance(msg, FaultInject):
            return "FAULT_INJECT", None, self._inject_values(msg)
        if isinstance(msg, FaultInjectAck):
            return "FAULT_INJECT_ACK", None, {
                "FaultKind": msg.kind, "Action": msg.action, "Result": msg.result,
                "Freshness": msg.freshness, "ActiveFaults": msg.active_faults,
            }
        raise TypeError(f"not a message of the contract: {msg!r}")

    def _inject_values(self, msg: FaultInject) -> dict[str, float]:
        """Return the FAULT_INJECT signal values, magnitude on the kind's mux signal."""
        values: dict[str, float] = {
            "FaultKind": msg.kind, "Action": msg.action, "RampTime": msg.ramp_s,
            "Freshness": msg.freshness, "Mac": msg.mac,
        }
        kind = self._sigs["FAULT_INJECT", "FaultKind"]
        signal = self._magnitude.get(FaultKind(int(kind.to_raw(msg.kind))))
        if (signal is None) != (msg.magnitude is None):
            need = "None" if signal is None else f"a value for {signal}"
            raise EncodeRangeError(f"FAULT_INJECT.magnitude of {msg.kind!r} must be {need}")
        if signal is not None and msg.magnitude is not None:
            values[signal] = msg.magnitude
        return values

    def _encode_generic(self, name: str, counter: int | None, values: dict[str, float]) -> bytes:
        """Encode through cantools (raw counts, checked here first), then add the CRC."""
        sigs = self._sigs
        raw: dict[str, RawValue] = {sig: sigs[name, sig].to_raw(v) for sig, v in values.items()}
        if counter is not None:
            raw["Counter"] = self._sigs[name, "Counter"].to_raw(counter)
            raw["Crc"] = 0
        try:
            payload = self._db.get_message_by_name(name).encode(raw, scaling=False, strict=True)
        except (EncodeError, ValueError) as exc:
            raise EncodeRangeError(f"{name}: {exc}") from exc
        if counter is None:
            return bytes(payload)
        crc = crc8_autosar_profile2(payload, DATA_IDS[name][counter])
        return bytes((crc,)) + bytes(payload[1:])

    # decode

    def decode(
        self,
        arbitration_id: int,
        data: Buffer,
        *,
        is_extended: bool = False,
        is_remote: bool = False,
        is_error: bool = False,
    ) -> Decoded | Rejected:
        """Decode one received frame; never raises (see the module doc for the checks)."""
        try:
            if is_error:
                return Rejected(RejectReason.OTHER, arbitration_id, "error frame")
            entry = None if is_extended else self._entries.get(arbitration_id)
            if entry is None:
                kind = "extended" if is_extended else "standard"
                return Rejected(RejectReason.UNKNOWN_ID, arbitration_id, f"unknown {kind} id")
            if is_remote:
                return Rejected(RejectReason.OTHER, arbitration_id, f"remote {entry.name}")
            if len(data) != entry.length:
                detail = f"{entry.name}: {len(data)} bytes, expected {entry.length}"
                return Rejected(RejectReason.LENGTH, arbitration_id, detail)
            return entry.decode(arbitration_id, data)
        except Exception as exc:  # decode must never raise
            return Rejected(RejectReason.OTHER, arbitration_id, f"{type(exc).__name__}: {exc}")

    def _build_entries(self) -> dict[int, _Entry]:
        """Return arbitration id -> decode entry for every message of the DBC."""
        builders: dict[str, _Builder] = {
            "NODE_STATUS": self._build_node_status,
            "SERVICE_STATUS": self._build_service_status,
            "FAULT_STATUS": self._build_fault_status,
            "FAULT_ESTIMATE": self._build_fault_estimate,
            "FAULT_INJECT": self._build_fault_inject,
            "FAULT_INJECT_ACK": self._build_fault_inject_ack,
        }
        entries: dict[int, _Entry] = {}
        for m in self._db.messages:
            if m.is_extended_frame:
                continue
            decoder: _Decoder
            if m.name == "SENSOR_DATA":
                decoder = self._decode_sensor
            elif m.name == "VALVE_CMD":
                decoder = self._decode_command
            else:
                decoder = self._generic_decoder(m, builders[m.name])
            entries[m.frame_id] = _Entry(m.name, m.length, decoder)
        return entries

    def _generic_decoder(self, message: DbcMessage, build: _Builder) -> _Decoder:
        """Return the cantools-based decoder of ``message`` (CRC, range, then build)."""
        name = message.name
        data_ids = DATA_IDS[name] if name in self._e2e else None
        sigs = {s.name: self._sigs[name, s.name] for s in message.signals}
        mux = self._sigs[name, "FaultKind"] if message.is_multiplexed() else None

        def decode(arbitration_id: int, data: Buffer) -> Decoded | Rejected:
            if data_ids is not None and data[0] != crc8_autosar_profile2(
                data, data_ids[data[1] & 0x0F]
            ):
                return Rejected(RejectReason.CRC, arbitration_id, f"{name}: bad CRC")
            if mux is not None and not mux.check_raw(data[0]):
                return Rejected(RejectReason.RANGE, arbitration_id, f"{mux.qualname}={data[0]}")
            decoded = message.decode(bytes(data), decode_choices=False, scaling=False)
            if not isinstance(decoded, dict):
                return Rejected(RejectReason.OTHER, arbitration_id, f"{name}: container")
            raw: dict[str, RawValue] = {}
            for signal, value in decoded.items():
                if not isinstance(value, int | float) or not sigs[signal].check_raw(value):
                    detail = f"{sigs[signal].qualname}={value!r} out of range"
                    return Rejected(RejectReason.RANGE, arbitration_id, detail)
                raw[signal] = value
            return build(raw)

        return decode

    def _phys(self, name: str, signal: str, raw: RawSignals) -> float:
        """Physical value of ``signal`` of message ``name`` from decoded raw values."""
        return self._sigs[name, signal].physical(raw[signal])

    def _build_node_status(self, r: RawSignals) -> NodeStatus:
        return NodeStatus(
            int(r["Counter"]), NodeState(int(r["State"])), FaultReaction(int(r["FaultReaction"])),
            bool(r["InjectionEnabled"]), bool(r["Lockstep"]), _rejected_counts(r),
        )

    def _build_service_status(self, r: RawSignals) -> ServiceStatus:
        return ServiceStatus(
            int(r["Counter"]), ServiceState(int(r["State"])), CommFault(int(r["CommFault"])),
            ControllerKind(int(r["Controller"])), _rejected_counts(r),
        )

    def _build_fault_status(self, r: RawSignals) -> FaultStatus:
        return FaultStatus(
            int(r["Counter"]), DetectedClass(int(r["DetectedClass"])),
            IsolatedFault(int(r["IsolatedFault"])), AccommodationState(int(r["Accommodation"])),
            bool(r["Alarm"]), self._phys("FAULT_STATUS", "DetectionTime", r),
        )

    def _build_fault_estimate(self, r: RawSignals) -> FaultEstimate:
        return FaultEstimate(
            int(r["Counter"]), IsolatedFault(int(r["IsolatedFault"])), float(r["SizeEstimate"]),
        )

    def _build_fault_inject(self, r: RawSignals) -> FaultInject:
        kind = FaultKind(int(r["FaultKind"]))
        signal = self._magnitude.get(kind)
        magnitude = None if signal is None else self._phys("FAULT_INJECT", signal, r)
        return FaultInject(
            kind, InjectAction(int(r["Action"])), self._phys("FAULT_INJECT", "RampTime", r),
            magnitude, int(r["Freshness"]), int(r["Mac"]),
        )

    def _build_fault_inject_ack(self, r: RawSignals) -> FaultInjectAck:
        return FaultInjectAck(
            FaultKind(int(r["FaultKind"])), InjectAction(int(r["Action"])),
            InjectResult(int(r["Result"])), int(r["Freshness"]), int(r["ActiveFaults"]),
        )

    def _magnitude_signals(self) -> dict[FaultKind, str]:
        """Return fault kind -> its multiplexed magnitude signal of FAULT_INJECT."""
        message = self._db.get_message_by_name("FAULT_INJECT")
        return {
            FaultKind(mux_id): s.name
            for s in message.signals
            for mux_id in (s.multiplexer_ids or ())
        }

    # fast paths: SENSOR_DATA and VALVE_CMD

    def _init_fast_paths(self) -> None:
        """Check the two fast-path layouts against the DBC and cache their limits."""
        for name in _FAST_LAYOUTS:
            _check_fast_layout(self._db.get_message_by_name(name))
        s = self._sigs
        self._sensor_id = self.frame_id("SENSOR_DATA")
        self._command_id = self.frame_id("VALVE_CMD")
        self._ids_sensor = DATA_IDS["SENSOR_DATA"]
        self._ids_command = DATA_IDS["VALVE_CMD"]
        self._pos = s["SENSOR_DATA", "Position"]
        self._p1 = s["SENSOR_DATA", "P1"]
        self._p2 = s["SENSOR_DATA", "P2"]
        self._spool = s["VALVE_CMD", "SpoolSetpoint"]
        self._states = _enum_table(NodeState, s["SENSOR_DATA", "NodeState"])
        self._words = _enum_table(ControlWord, s["VALVE_CMD", "ControlWord"])
        pos_div, spool_div = self._pos.reciprocal, self._spool.reciprocal
        if pos_div is None or spool_div is None or self._p1.lo != 0 or self._p2.lo != 0:
            raise ValueError("SENSOR_DATA/VALVE_CMD scaling or range unfit for the fast path")
        # decode constants: (pos lo, pos hi, p1 hi, p2 hi, pos divisor, p scale)
        self._sensor_k = (
            int(self._pos.lo), int(self._pos.hi), int(self._p1.hi), int(self._p2.hi),
            pos_div, float(self._p1.scale),
        )
        self._spool_k = (int(self._spool.lo), int(self._spool.hi), spool_div)

    def _encode_sensor(self, m: SensorData) -> bytes:
        """SENSOR_DATA by bit arithmetic: byte-identical to cantools + profile-2 CRC."""
        counter = _unsigned("SENSOR_DATA.Counter", m.counter, 4)
        state = m.node_state
        if not 0 <= state < 16 or self._states[state] is None:
            raise self._sigs["SENSOR_DATA", "NodeState"].error(state)
        pos = _fast_count(self._pos, m.position_m)
        p1 = _fast_count(self._p1, m.p1_pa)
        p2 = _fast_count(self._p2, m.p2_pa)
        v = counter << 8 | state << 12 | (pos & 0xFFFFF) << 16 | p1 << 36 | p2 << 50
        crc = crc8_autosar_profile2(v.to_bytes(8, "little"), self._ids_sensor[counter])
        return (v | crc).to_bytes(8, "little")

    def _decode_sensor(self, arbitration_id: int, data: Buffer) -> SensorData | Rejected:
        """SENSOR_DATA by bit arithmetic (length already checked)."""
        counter = data[1] & 0x0F
        if data[0] != crc8_autosar_profile2(data, self._ids_sensor[counter]):
            return Rejected(RejectReason.CRC, arbitration_id, "SENSOR_DATA: bad CRC")
        v = int.from_bytes(data, "little")
        state = self._states[(v >> 12) & 0x0F]
        pos = (((v >> 16) & 0xFFFFF) ^ 0x80000) - 0x80000  # sign-extend 20 bits
        p1 = (v >> 36) & 0x3FFF
        p2 = v >> 50
        pos_lo, pos_hi, p1_hi, p2_hi, pos_div, p_scale = self._sensor_k
        if state is None or not (pos_lo <= pos <= pos_hi and p1 <= p1_hi and p2 <= p2_hi):
            detail = f"SENSOR_DATA: state={(v >> 12) & 0x0F} pos={pos} p1={p1} p2={p2} counts"
            return Rejected(RejectReason.RANGE, arbitration_id, detail)
        return SensorData(counter, state, pos / pos_div, p1 * p_scale, p2 * p_scale)

    def _encode_command(self, m: ValveCommand) -> bytes:
        """VALVE_CMD by bit arithmetic: byte-identical to cantools + profile-2 CRC."""
        counter = _unsigned("VALVE_CMD.Counter", m.counter, 4)
        sensor_counter = _unsigned("VALVE_CMD.SensorCounter", m.sensor_counter, 4)
        word = m.control_word
        if not 0 <= word < 16 or self._words[word] is None:
            raise self._sigs["VALVE_CMD", "ControlWord"].error(word)
        spool = _fast_count(self._spool, m.spool_setpoint)
        v = counter << 8 | sensor_counter << 12 | word << 16 | (spool & 0xFFFF) << 24
        crc = crc8_autosar_profile2(v.to_bytes(5, "little"), self._ids_command[counter])
        return (v | crc).to_bytes(5, "little")

    def _decode_command(self, arbitration_id: int, data: Buffer) -> ValveCommand | Rejected:
        """VALVE_CMD by bit arithmetic (length already checked; bits 20..23 ignored)."""
        counter = data[1] & 0x0F
        if data[0] != crc8_autosar_profile2(data, self._ids_command[counter]):
            return Rejected(RejectReason.CRC, arbitration_id, "VALVE_CMD: bad CRC")
        word = self._words[data[2] & 0x0F]
        spool = ((data[3] | data[4] << 8) ^ 0x8000) - 0x8000  # sign-extend 16 bits
        spool_lo, spool_hi, spool_div = self._spool_k
        if word is None or not spool_lo <= spool <= spool_hi:
            detail = f"VALVE_CMD: control_word={data[2] & 0x0F} spool={spool} counts"
            return Rejected(RejectReason.RANGE, arbitration_id, detail)
        return ValveCommand(counter, data[1] >> 4, word, spool / spool_div)


def _fast_count(sig: _Sig, value: float) -> int:
    """``round(value / scale)`` checked against the signal's count range."""
    quotient = value / sig.scale
    if not sig.lo - 0.5 <= quotient <= sig.hi + 0.5:
        raise sig.error(value)
    count = round(quotient)
    if not sig.lo <= count <= sig.hi:
        raise sig.error(value)
    return count


_REJECT_SIGNALS: Final = (
    ("RejectedCrc", "crc"), ("RejectedCounter", "counter"), ("RejectedLength", "length"),
    ("RejectedRange", "range"), ("RejectedOther", "other"),
)


def _rejected_values(counts: RejectCounts) -> dict[str, float]:
    """Reject counters for the wire: modulo 256; negative counts raise EncodeRangeError."""
    values: dict[str, float] = {}
    for signal, field in _REJECT_SIGNALS:
        count = operator.index(getattr(counts, field))
        if count < 0:
            raise EncodeRangeError(f"RejectCounts.{field}={count} is negative")
        values[signal] = count % 256
    return values


def _rejected_counts(r: RawSignals) -> RejectCounts:
    """RejectCounts from decoded raw values (each modulo 256)."""
    return RejectCounts(**{field: int(r[signal]) for signal, field in _REJECT_SIGNALS})


# --- receiver ----------------------------------------------------------------------


class Receiver:
    """Stateless decode plus a per-message alive-counter check and reject counters.

    ``accept``: names of the messages this node consumes. Frames of other messages of
    the DBC are rejected as OTHER ("not accepted"); ids not in the DBC as UNKNOWN_ID.
    Accepted E2E frames whose counter check (:class:`dbc.e2e.CounterRx`) says REPEATED
    or WRONG_SEQUENCE are rejected as COUNTER. :attr:`counts` folds the reasons into
    the wire counters (UNKNOWN_ID and OTHER both into ``other``). Call :meth:`reset`
    for a message when its reception timeout expires.
    """

    def __init__(self, codec: Codec, accept: Iterable[str], max_delta: int = 3) -> None:
        """Receive the messages named in ``accept`` (KeyError for a name not in the DBC)."""
        self._codec = codec
        names = set(accept)
        self._accept = frozenset(codec.frame_id(name) for name in names)
        self._rx = {
            codec.frame_id(name): CounterRx(max_delta) for name in names if codec.is_e2e(name)
        }
        self._status: dict[int, E2EStatus] = {}
        self._counts = dict.fromkeys(RejectReason, 0)
        self._foreign = frozenset(
            m.frame_id for m in codec.database.messages if m.frame_id not in self._accept
        )

    def is_foreign(self, arbitration_id: int, *, is_extended: bool = False,
                   is_error: bool = False) -> bool:
        """True for a data frame of another message of the contract (another node's
        traffic): a caller may skip it without counting it as a rejection."""
        return not (is_error or is_extended) and arbitration_id in self._foreign

    @property
    def counts(self) -> RejectCounts:
        """Rejections so far, folded into the wire counters (full counts)."""
        return RejectCounts.from_reasons(self._counts)

    @property
    def reason_counts(self) -> Mapping[RejectReason, int]:
        """Rejections so far by reason (a copy)."""
        return dict(self._counts)

    def status(self, name: str) -> E2EStatus | None:
        """Counter status of the last CRC- and range-valid frame of ``name`` (None: none yet)."""
        return self._status.get(self._codec.frame_id(name))

    def status_of(self, frame_id: int) -> E2EStatus | None:
        """:meth:`status` by frame id (per frame: no name lookup)."""
        return self._status.get(frame_id)

    def reset(self, name: str | None = None) -> None:
        """Resynchronise the counter check of ``name`` (all messages if None): after a timeout."""
        ids = list(self._rx) if name is None else [self._codec.frame_id(name)]
        for frame_id in ids:
            if frame_id in self._rx:
                self._rx[frame_id].reset()
                self._status.pop(frame_id, None)

    def receive(
        self,
        arbitration_id: int,
        data: Buffer,
        *,
        is_extended: bool = False,
        is_remote: bool = False,
        is_error: bool = False,
    ) -> Decoded | Rejected:
        """Decode, check the counter and count rejections; never raises."""
        try:
            result = self._receive(arbitration_id, data, is_extended, is_remote, is_error)
        except Exception as exc:  # receive must never raise
            result = Rejected(RejectReason.OTHER, arbitration_id, f"{type(exc).__name__}: {exc}")
        if isinstance(result, Rejected):
            self._counts[result.reason] += 1
        return result

    def _receive(
        self, arbitration_id: int, data: Buffer, is_extended: bool, is_remote: bool,
        is_error: bool,
    ) -> Decoded | Rejected:
        if arbitration_id not in self._accept and not (is_extended or is_error):
            name = self._codec.message_name(arbitration_id)
            if name is not None:
                return Rejected(RejectReason.OTHER, arbitration_id, f"{name} not accepted")
        result = self._codec.decode(
            arbitration_id, data, is_extended=is_extended, is_remote=is_remote,
            is_error=is_error,
        )
        rx = None if result.__class__ is Rejected else self._rx.get(arbitration_id)
        if rx is None:
            return result
        last, counter = rx.last, data[1] & 0x0F
        status = rx.check(counter)
        self._status[arbitration_id] = status
        if status.accepted:
            return result
        name = self._codec.message_name(arbitration_id)
        detail = f"{name}: {status.name} counter {counter} after {last}"
        return Rejected(RejectReason.COUNTER, arbitration_id, detail)
