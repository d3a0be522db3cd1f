"""Shared by the codec and receiver tests: the contract's database, helpers that build raw
frames with cantools, and hypothesis strategies for every message."""

from typing import Any

import cantools
from hypothesis import strategies as st

from dbc.codec import Codec
from dbc.database import DBC_PATH
from dbc.e2e import DATA_IDS, crc8_autosar_profile2
from dbc.messages import (
    MESSAGE_NAMES,
    AccommodationState,
    CommFault,
    ControllerKind,
    ControlWord,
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
    RejectCounts,
    SensorData,
    ServiceState,
    ServiceStatus,
    StandstillTest,
    SupplyData,
    TestState,
    ValveCommand,
)

CODEC = Codec()
DB = CODEC.database
MESSAGE_TYPES = (*MESSAGE_NAMES,)
ALL_NAMES = [m.name for m in DB.messages]


def dbc_signal(message: str, signal: str) -> Any:
    """The cantools signal ``signal`` of ``message``."""
    return DB.get_message_by_name(message).get_signal_by_name(signal)


def reference_decode(name: str, data: bytes) -> dict[str, Any]:
    """cantools' scaled decode (no choices) of ``data`` as message ``name``."""
    decoded = DB.get_message_by_name(name).decode(data, decode_choices=False)
    assert isinstance(decoded, dict)
    return decoded


def with_crc(name: str, data: bytes) -> bytes:
    """Put the correct profile-2 CRC into byte 0 of ``data`` (for message ``name``)."""
    crc = crc8_autosar_profile2(data, DATA_IDS[name][data[1] & 0x0F])
    return bytes([crc]) + data[1:]


def raw_frame(name: str, **raw: float) -> bytes:
    """Encode raw counts with cantools (no range check) and a correct CRC if E2E."""
    message = DB.get_message_by_name(name)
    signals: dict[str, float] = {s.name: 0 for s in message.signals}
    signals.update(raw)
    kind = int(signals.get("FaultKind", 1))
    if name == "FAULT_INJECT" and kind not in FaultKind.__members__.values():
        signals["FaultKind"] = FaultKind.P1_STUCK  # cantools cannot encode an undefined mux
        data = bytes([kind]) + bytes(message.encode(signals, scaling=False, strict=False))[1:]
        return data
    data = bytes(message.encode(signals, scaling=False, strict=False))
    return with_crc(name, data) if name in DATA_IDS else data


def dbc_text_before_the_tests() -> str:
    """The contract as logs recorded before the active tests carry it."""
    lines = DBC_PATH.read_text().splitlines(keepends=True)
    out, skip = [], False
    for line in lines:
        if line.startswith(("BO_ 528 ", "BO_ 1168 ")):
            skip = True
        if skip:
            skip = line.strip() != ""
            continue
        if any(k in line for k in ("TestState", "TestKind", " 528 ", " 1168 ", "MACHINE")):
            continue
        out.append(line)
    text = "".join(out).replace("BU_: VALVE_NODE SERVICE TOOL MACHINE", "BU_: VALVE_NODE SERVICE TOOL")
    cantools.database.load_string(text, "dbc", strict=True)
    return text


# --- strategies --------------------------------------------------------------------

counters = st.integers(0, 15)


def floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Finite floats in [lo, hi] (both ends included)."""
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


reject_counts = st.builds(RejectCounts, *[st.integers(0, 10**6)] * 5)
sensor_data = st.builds(
    SensorData, counters, st.sampled_from(NodeState), floats(-0.12, 0.12),
    floats(0, 1e7), floats(0, 1e7), st.booleans(),
)
supply_data = st.builds(SupplyData, counters, floats(0, 4e7))
valve_commands = st.builds(
    ValveCommand, counters, counters, st.sampled_from(ControlWord), floats(-1, 1)
)
node_status = st.builds(
    NodeStatus, counters, st.sampled_from(NodeState), st.sampled_from(FaultReaction),
    st.booleans(), st.booleans(), reject_counts,
)
service_status = st.builds(
    ServiceStatus, counters, st.sampled_from(ServiceState), st.sampled_from(CommFault),
    st.sampled_from(ControllerKind), reject_counts,
)
fault_status = st.builds(
    FaultStatus, counters, st.sampled_from(DetectedClass), st.sampled_from(IsolatedFault),
    st.sampled_from(AccommodationState), st.booleans(), floats(0, 4294967.295),
    st.sampled_from(TestState),
)
fault_estimate = st.builds(
    FaultEstimate, counters, st.sampled_from(IsolatedFault), floats(-3.4e38, 3.4e38),
    floats(0.0, 0.0255), st.sampled_from(StandstillTest),
)
fault_confidence = st.builds(FaultConfidence, counters, st.sampled_from(IsolatedFault),
                             floats(0.0, 1.0))
machine_status = st.builds(MachineStatus, counters, st.booleans())


def magnitudes(kind: FaultKind) -> st.SearchStrategy[float | None]:
    limits = CODEC.magnitude_range(kind)
    return st.none() if limits is None else floats(*limits)


fault_inject = st.sampled_from(FaultKind).flatmap(
    lambda kind: st.builds(
        FaultInject, st.just(kind), st.sampled_from(InjectAction), floats(0, 31.5),
        magnitudes(kind), st.integers(0, 255), st.integers(0, 2**24 - 1),
    )
)
fault_inject_ack = st.builds(
    FaultInjectAck, st.sampled_from(FaultKind), st.sampled_from(InjectAction),
    st.sampled_from(InjectResult), st.integers(0, 255), st.integers(0, 65535),
)
messages: st.SearchStrategy[Message] = st.one_of(
    sensor_data, valve_commands, supply_data, node_status, service_status, fault_status, fault_estimate,
    fault_confidence, machine_status, fault_inject, fault_inject_ack,
)
