"""Thin typed codec of the ehfdi CAN contract (``dbc/ehfdi.dbc``), used by both nodes.

* Messages are frozen dataclasses with SI units in their field names; enumerations are
  ``IntEnum`` classes named after the DBC's VAL_ tables (``ENUM_SIGNALS`` says which).
* :meth:`Codec.encode` turns a message into ``(arbitration_id, payload)``; for E2E
  protected messages the caller sets ``counter`` and the codec computes the profile-2 CRC
  with the data ID of that counter (:data:`dbc.e2e.DATA_IDS`).
* :meth:`Codec.decode` is stateless and never raises; it returns a message or a
  :class:`Rejected`. :class:`dbc.receiver.Receiver` adds the alive-counter check and
  reject counters.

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

from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeAlias

import cantools
from cantools.database.can import Database, EncodeError
from cantools.database.can import Message as DbcMessage

from .database import DBC_PATH, load_database, node_database
from .e2e import DATA_IDS, crc8_autosar_profile2, derive_data_ids
from .fast_path import FastPaths
from .messages import (
    AccommodationState,
    CommFault,
    ControllerKind,
    Decoded,
    DetectedClass,
    FaultConfidence,
    FaultEstimate,
    FaultInject,
    FaultInjectAck,
    FaultKind,
    FaultReaction,
    FaultStatus,
    InjectAction,
    InjectResult,
    IsolatedFault,
    MachineStatus,
    Message,
    NodeState,
    NodeStatus,
    Rejected,
    RejectReason,
    SensorData,
    ServiceState,
    ServiceStatus,
    StandstillTest,
    SupplyData,
    TestState,
    ValveCommand,
)
from .signals import (
    EncodeRangeError,
    RawSignals,
    RawValue,
    SignalSpec,
    reject_count_values,
    reject_counts_from_raw,
)

__all__ = ["Buffer", "Codec"]

Buffer: TypeAlias = bytes | bytearray | memoryview
"""What ``decode``/``receive`` accept as frame data (python-can gives a bytearray)."""


# --- the codec ---------------------------------------------------------------------

_Decoder: TypeAlias = Callable[[int, Buffer], Decoded | Rejected]
_Builder: TypeAlias = Callable[[RawSignals], Message]


@dataclass(frozen=True, slots=True)
class _Entry:
    """What decode needs to know about one arbitration id."""

    name: str
    length: int
    decode: _Decoder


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
            (m.name, s.name): SignalSpec.of(m.name, s) for m in self._db.messages for s in m.signals
        }
        self._e2e = {m.name for m in self._db.messages if m.name in DATA_IDS}
        # E2E data ids from the frame's own id (node 1: the contract's DATA_IDS): a frame of
        # another axis read under this axis's id fails its CRC
        self._data_ids = {m.name: derive_data_ids(m.frame_id) for m in self._db.messages
                          if m.name in self._e2e}
        self._magnitude = self._magnitude_signals()
        self._fast = FastPaths(self._db, self._sigs, self._data_ids)
        self._sensor_id, self._command_id = self._fast.sensor_id, self._fast.command_id
        self._entries = self._build_entries()

    @classmethod
    def for_node(cls, node_id: int) -> "Codec":
        """The codec of the axis with ``node_id`` (:func:`node_database`)."""
        db, text = node_database(node_id)
        return cls(db if node_id != 1 else None, dbc_text=text)

    def frame_ids(self) -> frozenset[int]:
        """Every arbitration id of the codec's DBC (the ids of its axis)."""
        return frozenset(self._entries)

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

    def has_message(self, name: str) -> bool:
        """True when the DBC defines message ``name`` (a log's older DBC may not)."""
        return any(m.name == name for m in self._db.messages)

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
            return self._sensor_id, self._fast.encode_sensor(msg)
        if isinstance(msg, ValveCommand):
            return self._command_id, self._fast.encode_command(msg)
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
                **reject_count_values(msg.rejected),
            }
        if isinstance(msg, SupplyData):
            return "SUPPLY_DATA", msg.counter, {"SupplyPressure": msg.supply_pressure_pa}
        if isinstance(msg, ServiceStatus):
            return "SERVICE_STATUS", msg.counter, {
                "State": msg.state, "CommFault": msg.comm_fault,
                "Controller": msg.controller, **reject_count_values(msg.rejected),
            }
        if isinstance(msg, FaultStatus):
            values = {
                "DetectedClass": msg.detected_class, "IsolatedFault": msg.isolated_fault,
                "Accommodation": msg.accommodation, "Alarm": int(msg.alarm),
                "DetectionTime": msg.detection_time_s,
            }
            return "FAULT_STATUS", msg.counter, self._carried(
                "FAULT_STATUS", values, TestState=msg.test_state)
        if isinstance(msg, FaultEstimate):
            values = {"IsolatedFault": msg.isolated_fault, "SizeEstimate": msg.size_estimate}
            return "FAULT_ESTIMATE", msg.counter, self._carried(
                "FAULT_ESTIMATE", values, PositionUncertainty=msg.position_uncertainty_m,
                TestKind=msg.test_kind)
        if isinstance(msg, FaultConfidence):
            return "FAULT_CONFIDENCE", msg.counter, {
                "IsolatedFault": msg.isolated_fault, "Confidence": msg.confidence}
        if isinstance(msg, MachineStatus):
            return "MACHINE_STATUS", msg.counter, {"TestPermit": int(msg.test_permit)}
        if isinstance(msg, FaultInject):
            return "FAULT_INJECT", None, self._inject_values(msg)
        if isinstance(msg, FaultInjectAck):
            return "FAULT_INJECT_ACK", None, {
                "FaultKind": msg.kind, "Action": msg.action, "Result": msg.result,
                "Freshness": msg.freshness, "ActiveFaults": msg.active_faults,
            }
        raise TypeError(f"not a message of the contract: {msg!r}")

    def _carried(self, name: str, values: dict[str, float], **later: float) -> dict[str, float]:
        """``values`` with the signals ``later`` added where the DBC carries them (a log's
        DBC from before they existed does not: its frames are encoded as they were)."""
        values.update({s: v for s, v in later.items() if (name, s) in self._sigs})
        return values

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
        crc = crc8_autosar_profile2(payload, self._data_ids[name][counter])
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
            "SUPPLY_DATA": self._build_supply,
            "SERVICE_STATUS": self._build_service_status,
            "FAULT_STATUS": self._build_fault_status,
            "FAULT_ESTIMATE": self._build_fault_estimate,
            "FAULT_CONFIDENCE": self._build_fault_confidence,
            "MACHINE_STATUS": self._build_machine_status,
            "FAULT_INJECT": self._build_fault_inject,
            "FAULT_INJECT_ACK": self._build_fault_inject_ack,
        }
        entries: dict[int, _Entry] = {}
        for m in self._db.messages:
            if m.is_extended_frame:
                continue
            decoder: _Decoder
            if m.name == "SENSOR_DATA":
                decoder = self._fast.decode_sensor
            elif m.name == "VALVE_CMD":
                decoder = self._fast.decode_command
            else:
                decoder = self._generic_decoder(m, builders[m.name])
            entries[m.frame_id] = _Entry(m.name, m.length, decoder)
        return entries

    def _generic_decoder(self, message: DbcMessage, build: _Builder) -> _Decoder:
        """Return the cantools-based decoder of ``message`` (CRC, range, then build)."""
        name = message.name
        data_ids = self._data_ids[name] if name in self._e2e else None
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
            bool(r["InjectionEnabled"]), bool(r["Lockstep"]), reject_counts_from_raw(r),
        )

    def _build_supply(self, r: RawSignals) -> SupplyData:
        return SupplyData(int(r["Counter"]), self._phys("SUPPLY_DATA", "SupplyPressure", r))

    def _build_service_status(self, r: RawSignals) -> ServiceStatus:
        return ServiceStatus(
            int(r["Counter"]), ServiceState(int(r["State"])), CommFault(int(r["CommFault"])),
            ControllerKind(int(r["Controller"])), reject_counts_from_raw(r),
        )

    def _build_fault_status(self, r: RawSignals) -> FaultStatus:
        return FaultStatus(
            int(r["Counter"]), DetectedClass(int(r["DetectedClass"])),
            IsolatedFault(int(r["IsolatedFault"])), AccommodationState(int(r["Accommodation"])),
            bool(r["Alarm"]), self._phys("FAULT_STATUS", "DetectionTime", r),
            # (absent from the DBC of logs recorded by earlier versions)
            TestState(int(r["TestState"])) if "TestState" in r else TestState.NONE,
        )

    def _build_fault_estimate(self, r: RawSignals) -> FaultEstimate:
        return FaultEstimate(
            int(r["Counter"]), IsolatedFault(int(r["IsolatedFault"])), float(r["SizeEstimate"]),
            # (absent from the DBC of logs recorded by earlier versions)
            self._phys("FAULT_ESTIMATE", "PositionUncertainty", r)
            if "PositionUncertainty" in r else 0.0,
            StandstillTest(int(r["TestKind"])) if "TestKind" in r else StandstillTest.NONE,
        )

    def _build_fault_confidence(self, r: RawSignals) -> FaultConfidence:
        return FaultConfidence(int(r["Counter"]), IsolatedFault(int(r["IsolatedFault"])),
                               self._phys("FAULT_CONFIDENCE", "Confidence", r))

    def _build_machine_status(self, r: RawSignals) -> MachineStatus:
        return MachineStatus(int(r["Counter"]), bool(r["TestPermit"]))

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
