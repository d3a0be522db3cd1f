"""dbc.codec: the DBC contract, enums, round trips, range errors, fast paths equal to cantools."""

import dataclasses
import math
from decimal import Decimal
from typing import Any

import cantools
import pytest
from cantools.autosar.end_to_end import compute_profile2_crc
from hypothesis import example, given, settings
from hypothesis import strategies as st
from support.codec_cases import (
    ALL_NAMES,
    CODEC,
    DB,
    counters,
    dbc_signal,
    floats,
    messages,
    raw_frame,
    reference_decode,
    sensor_data,
    valve_commands,
    with_crc,
)

from dbc.database import DBC_PATH, load_database
from dbc.e2e import DATA_IDS, E2E_FRAME_IDS
from dbc.messages import (
    ENUM_SIGNALS,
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
    IsolatedFault,
    MachineStatus,
    Message,
    NodeState,
    NodeStatus,
    RejectCounts,
    Rejected,
    RejectReason,
    SensorData,
    ServiceStatus,
    StandstillTest,
    SupplyData,
    TestState,
    ValveCommand,
)
from dbc.signals import EncodeRangeError

# --- the DBC -----------------------------------------------------------------------


def test_dbc_loads_strict() -> None:
    db = cantools.database.load_file(DBC_PATH, strict=True)
    assert isinstance(db, cantools.database.can.Database)
    assert sorted(m.name for m in db.messages) == sorted(ALL_NAMES)
    assert load_database() is load_database()
    assert all(not m.is_extended_frame for m in db.messages)


def test_every_message_has_a_dataclass() -> None:
    assert sorted(MESSAGE_NAMES.values()) == sorted(ALL_NAMES)


def test_e2e_messages_are_those_with_crc_and_counter() -> None:
    protected = {
        m.name for m in DB.messages if {"Crc", "Counter"} <= {s.name for s in m.signals}
    }
    assert protected == set(DATA_IDS) == set(E2E_FRAME_IDS)
    for name in protected:
        assert E2E_FRAME_IDS[name] == CODEC.frame_id(name)
        assert CODEC.is_e2e(name)
        crc, counter = dbc_signal(name, "Crc"), dbc_signal(name, "Counter")
        assert (crc.start, crc.length, counter.start, counter.length) == (0, 8, 8, 4)


def test_enums_match_dbc_value_tables() -> None:
    for enum, pairs in ENUM_SIGNALS.items():
        members = {member.value: member.name for member in enum}
        for message, signal in pairs:
            choices = dbc_signal(message, signal).choices
            assert {int(k): str(v) for k, v in choices.items()} == members, (message, signal)


def test_every_dbc_value_table_has_an_enum() -> None:
    covered = {pair for pairs in ENUM_SIGNALS.values() for pair in pairs}
    with_tables = {(m.name, s.name) for m in DB.messages for s in m.signals if s.choices}
    assert covered == with_tables


def test_reject_reason_members() -> None:
    assert [r.name for r in RejectReason] == [
        "UNKNOWN_ID", "LENGTH", "CRC", "COUNTER", "RANGE", "OTHER",
    ]


def test_kinds_without_magnitude() -> None:
    without = {k for k in FaultKind if CODEC.magnitude_signal(k) is None}
    assert without == {FaultKind.P1_STUCK, FaultKind.P2_STUCK, FaultKind.POSITION_STUCK}
    assert CODEC.magnitude_range(FaultKind.BULK_MODULUS) == (1e5, 6553500000.0)


def test_codec_helpers() -> None:
    assert CODEC.frame_id("SENSOR_DATA") == 0x181
    assert CODEC.message_name(0x201) == "VALVE_CMD"
    assert CODEC.message_name(0x7FF) is None
    assert not CODEC.is_e2e("FAULT_INJECT")


# --- round trips -------------------------------------------------------------------


def _resolution(msg: Message, field: str) -> float:
    """One count of ``field`` of ``msg`` in its unit."""
    name = MESSAGE_NAMES[type(msg)]
    signals = {
        "position_m": "Position", "p1_pa": "P1", "p2_pa": "P2",
        "spool_setpoint": "SpoolSetpoint", "detection_time_s": "DetectionTime",
        "ramp_s": "RampTime", "supply_pressure_pa": "SupplyPressure",
        "position_uncertainty_m": "PositionUncertainty", "confidence": "Confidence",
    }
    if field == "magnitude":
        assert isinstance(msg, FaultInject)
        signal = CODEC.magnitude_signal(msg.kind)
        assert signal is not None
        return float(dbc_signal(name, signal).scale)
    return float(dbc_signal(name, signals[field]).scale)


def assert_round_trip(original: Message, decoded: Message) -> None:
    """Equal fields; floats within half a count (float32: half an ulp); counts mod 256."""
    assert type(decoded) is type(original)
    names = (original._fields if isinstance(original, tuple)  # the per-sample NamedTuples
             else tuple(f.name for f in dataclasses.fields(original)))
    for name in names:
        want, got = getattr(original, name), getattr(decoded, name)
        if isinstance(want, RejectCounts):
            assert got == RejectCounts(*(getattr(want, f.name) % 256 for f in dataclasses.fields(want)))
        elif name == "size_estimate":
            assert abs(got - want) <= max(abs(want) * 2.0**-24, 2.0**-149)
        elif isinstance(want, float):
            tolerance = _resolution(original, name) * (0.5 + 1e-9)
            assert abs(got - want) <= tolerance, name
        else:
            assert got == want, name
            assert type(got) is type(want) or isinstance(want, int), name


@given(messages)
def test_every_message_round_trips(msg: Message) -> None:
    arbitration_id, data = CODEC.encode(msg)
    assert arbitration_id == CODEC.frame_id(MESSAGE_NAMES[type(msg)])
    assert len(data) == DB.get_message_by_frame_id(arbitration_id).length
    decoded = CODEC.decode(arbitration_id, data)
    assert not isinstance(decoded, Rejected), decoded
    assert_round_trip(msg, decoded)
    assert CODEC.encode(decoded) == (arbitration_id, data)


def cantools_signals(msg: Message) -> dict[str, float]:
    """Physical DBC signal values of ``msg``, written independently of the codec."""
    values: dict[str, float] = {}
    if isinstance(msg, SensorData):
        values = {"NodeState": msg.node_state, "ReferenceMark": int(msg.reference_mark),
                  "Position": msg.position_m, "P1": msg.p1_pa, "P2": msg.p2_pa}
    elif isinstance(msg, ValveCommand):
        values = {"SensorCounter": msg.sensor_counter, "ControlWord": msg.control_word,
                  "SpoolSetpoint": msg.spool_setpoint}
    elif isinstance(msg, NodeStatus | ServiceStatus):
        r = msg.rejected
        values = {"State": msg.state, "RejectedCrc": r.crc % 256,
                  "RejectedCounter": r.counter % 256, "RejectedLength": r.length % 256,
                  "RejectedRange": r.range % 256, "RejectedOther": r.other % 256}
        if isinstance(msg, NodeStatus):
            values |= {"FaultReaction": msg.fault_reaction,
                       "InjectionEnabled": msg.injection_enabled, "Lockstep": msg.lockstep}
        else:
            values |= {"CommFault": msg.comm_fault, "Controller": msg.controller}
    elif isinstance(msg, FaultStatus):
        values = {"DetectedClass": msg.detected_class, "IsolatedFault": msg.isolated_fault,
                  "Accommodation": msg.accommodation, "Alarm": msg.alarm,
                  "DetectionTime": msg.detection_time_s, "TestState": msg.test_state}
    elif isinstance(msg, FaultEstimate):
        values = {"IsolatedFault": msg.isolated_fault, "SizeEstimate": msg.size_estimate,
                  "PositionUncertainty": msg.position_uncertainty_m, "TestKind": msg.test_kind}
    elif isinstance(msg, FaultConfidence):
        values = {"IsolatedFault": msg.isolated_fault, "Confidence": msg.confidence}
    elif isinstance(msg, MachineStatus):
        values = {"TestPermit": msg.test_permit}
    elif isinstance(msg, SupplyData):
        values = {"SupplyPressure": msg.supply_pressure_pa}
    elif isinstance(msg, FaultInject):
        values = {"FaultKind": msg.kind, "Action": msg.action, "RampTime": msg.ramp_s,
                  "Freshness": msg.freshness, "Mac": msg.mac}
        signal = CODEC.magnitude_signal(msg.kind)
        if signal is not None and msg.magnitude is not None:
            values[signal] = msg.magnitude
    else:
        values = {"FaultKind": msg.kind, "Action": msg.action, "Result": msg.result,
                  "Freshness": msg.freshness, "ActiveFaults": msg.active_faults}
    if hasattr(msg, "counter"):
        values["Counter"] = msg.counter
    return {k: int(v) if isinstance(v, int) else v for k, v in values.items()}


def cantools_encode(msg: Message) -> bytes:
    """Reference encoding: cantools (strict, scaled) plus cantools' profile-2 CRC."""
    name = MESSAGE_NAMES[type(msg)]
    signals = cantools_signals(msg)
    if name not in DATA_IDS:
        return bytes(DB.get_message_by_name(name).encode(signals, strict=True))
    data = bytes(DB.get_message_by_name(name).encode({"Crc": 0, **signals}, strict=True))
    crc = compute_profile2_crc(data, DATA_IDS[name][int(signals["Counter"])])
    assert crc is not None
    return bytes([crc]) + data[1:]


@pytest.mark.slow
@settings(max_examples=300)
@given(messages)
def test_encoding_equals_cantools_for_every_message(msg: Message) -> None:
    assert CODEC.encode(msg) == (CODEC.frame_id(MESSAGE_NAMES[type(msg)]), cantools_encode(msg))


@pytest.mark.parametrize(
    "msg",
    [
        SensorData(0, NodeState.ACTIVE, 0.12, 1e7, 0.0),
        SensorData(15, NodeState.FAULT_DISABLED, -0.12, 0.0, 1e7),
        SensorData(7, NodeState.ACTIVE, 0.05, 3e6, 2e6, True),
        ValveCommand(0, 15, ControlWord.RESET_FAULT, 1.0),
        ValveCommand(15, 0, ControlWord.DISABLE, -1.0),
        FaultStatus(0, DetectedClass.NONE, IsolatedFault.NONE, AccommodationState.OFF, False, 0),
        FaultStatus(9, DetectedClass.LEAKAGE, IsolatedFault.INTERNAL_LEAKAGE,
                    AccommodationState.ACTIVE, True, 4294967.295, TestState.ABORTED),
        FaultEstimate(3, IsolatedFault.UNKNOWN, 3.4e38),
        FaultEstimate(4, IsolatedFault.POSITION_SENSOR_DRIFT, 1e-3, 0.0255),
        FaultEstimate(5, IsolatedFault.VALVE_NULL_SHIFT, 0.03, 0.0,
                      StandstillTest.PRESSURE_CONSISTENCY),
        FaultConfidence(0, IsolatedFault.NONE, 0.0),
        FaultConfidence(15, IsolatedFault.VALVE_NULL_SHIFT, 1.0),
        MachineStatus(0, False),
        MachineStatus(15, True),
        FaultInject(FaultKind.BULK_MODULUS, InjectAction.CLEAR, 31.5, 6553500000.0, 255, 2**24 - 1),
        FaultInject(FaultKind.P1_BIAS, InjectAction.INJECT, 0.0, -32768000.0, 0, 0),
        FaultInject(FaultKind.POSITION_STUCK, InjectAction.CLEAR_ALL, 0.0, None, 1, 2),
        NodeStatus(1, NodeState.HOLD, FaultReaction.INVALID_COMMAND_CENTRE, True, True,
                   RejectCounts(255, 256, 257, 0, 1000)),
    ],
)
def test_limits_round_trip(msg: Message) -> None:
    arbitration_id, data = CODEC.encode(msg)
    decoded = CODEC.decode(arbitration_id, data)
    assert not isinstance(decoded, Rejected), decoded
    assert_round_trip(msg, decoded)


@given(count=st.integers(-120000, 120000), p1=st.integers(0, 10000), spool=st.integers(-16384, 16384))
def test_decoded_values_are_nearest_doubles_of_decimal_values(
    count: int, p1: int, spool: int
) -> None:
    sensor = CODEC.decode(0x181, raw_frame("SENSOR_DATA", Position=count, P1=p1, P2=p1))
    assert isinstance(sensor, SensorData)
    assert sensor.position_m == float(Decimal(count) * Decimal("0.000001"))
    assert sensor.p1_pa == sensor.p2_pa == p1 * 1000.0
    command = CODEC.decode(0x201, raw_frame("VALVE_CMD", SpoolSetpoint=spool))
    assert isinstance(command, ValveCommand)
    assert command.spool_setpoint == spool / 16384


def test_no_float_noise() -> None:
    sensor = CODEC.decode(0x181, raw_frame("SENSOR_DATA", Position=12345))
    assert isinstance(sensor, SensorData)
    assert sensor.position_m == 0.012345
    status = CODEC.decode(0x090, raw_frame("FAULT_STATUS", DetectionTime=12345))
    assert isinstance(status, FaultStatus)
    assert status.detection_time_s == 12.345
    confidence = CODEC.decode(0x490, raw_frame("FAULT_CONFIDENCE", Confidence=70))
    assert isinstance(confidence, FaultConfidence)
    assert confidence.confidence == 0.35


# --- encode range errors -----------------------------------------------------------


@pytest.mark.parametrize(
    "msg",
    [
        SensorData(0, NodeState.ACTIVE, math.nan, 0.0, 0.0),
        SensorData(0, NodeState.ACTIVE, 0.0, math.inf, 0.0),
        SensorData(0, NodeState.ACTIVE, 0.1201, 0.0, 0.0),
        SensorData(0, NodeState.ACTIVE, 0.0, -600.0, 0.0),
        SensorData(0, NodeState.ACTIVE, 0.0, 0.0, 10_000_600.0),
        SensorData(16, NodeState.ACTIVE, 0.0, 0.0, 0.0),
        SensorData(0, 8, 0.0, 0.0, 0.0),  # type: ignore[arg-type]
        ValveCommand(0, 0, ControlWord.ACTIVE, 1.0001),
        ValveCommand(0, 0, ControlWord.ACTIVE, math.nan),
        ValveCommand(0, -1, ControlWord.ACTIVE, 0.0),
        ValveCommand(0, 0, 4, 0.0),  # type: ignore[arg-type]
        FaultStatus(0, DetectedClass.NONE, max(IsolatedFault) + 1, AccommodationState.OFF, False, 0.0),  # type: ignore[arg-type]
        FaultStatus(0, DetectedClass.NONE, IsolatedFault.NONE, AccommodationState.OFF, False, -1.0),
        FaultStatus(16, DetectedClass.NONE, IsolatedFault.NONE, AccommodationState.OFF, False, 0.0),
        FaultEstimate(0, IsolatedFault.NONE, math.nan),
        FaultEstimate(0, IsolatedFault.NONE, -math.inf),
        FaultEstimate(0, IsolatedFault.NONE, 3.41e38),
        FaultEstimate(0, IsolatedFault.NONE, 0.0, 0.0, 6),  # type: ignore[arg-type]
        FaultStatus(0, DetectedClass.NONE, IsolatedFault.NONE, AccommodationState.OFF, False, 0.0,
                    8),  # type: ignore[arg-type]
        FaultConfidence(0, IsolatedFault.NONE, 1.0026),
        FaultConfidence(0, IsolatedFault.NONE, -0.003),
        FaultConfidence(0, IsolatedFault.NONE, math.nan),
        FaultConfidence(16, IsolatedFault.NONE, 0.5),
        MachineStatus(16, True),
        FaultInject(FaultKind.BULK_MODULUS, InjectAction.INJECT, 0.0, None, 0, 0),
        FaultInject(FaultKind.BULK_MODULUS, InjectAction.INJECT, 0.0, 0.0, 0, 0),
        FaultInject(FaultKind.P1_STUCK, InjectAction.INJECT, 0.0, 1.0, 0, 0),
        FaultInject(FaultKind.VALVE_GAIN, InjectAction.INJECT, 32.0, 1.0, 0, 0),
        FaultInject(FaultKind.VALVE_GAIN, InjectAction.INJECT, 0.0, 1.0, 0, 2**24),
        FaultInject(0, InjectAction.INJECT, 0.0, None, 0, 0),  # type: ignore[arg-type]
        FaultInjectAck(FaultKind.P1_BIAS, InjectAction.INJECT, 7, 0, 0),  # type: ignore[arg-type]
        NodeStatus(0, NodeState.INIT, FaultReaction.NONE, False, False, RejectCounts(crc=-1)),
        ServiceStatus(0, 4, CommFault.OK, ControllerKind.P, RejectCounts()),  # type: ignore[arg-type]
    ],
)
def test_out_of_range_values_raise(msg: Message) -> None:
    with pytest.raises(EncodeRangeError):
        CODEC.encode(msg)


def test_encode_range_error_is_value_error() -> None:
    assert issubclass(EncodeRangeError, ValueError)


def test_encode_rejects_foreign_objects() -> None:
    with pytest.raises(TypeError):
        CODEC.encode(object())  # type: ignore[arg-type]


def test_half_count_beyond_limit_is_the_limit() -> None:
    _, data = CODEC.encode(SensorData(0, NodeState.ACTIVE, 0.1200004, 0.0, 0.0))
    decoded = CODEC.decode(0x181, data)
    assert isinstance(decoded, SensorData)
    assert decoded.position_m == 0.12


wild_floats = st.floats(allow_nan=True, allow_infinity=True) | floats(-2e7, 2e7)
wild_ints = st.integers(-3, 20)


@given(
    st.one_of(
        st.builds(SensorData, wild_ints, wild_ints, wild_floats, wild_floats, wild_floats),
        st.builds(ValveCommand, wild_ints, wild_ints, wild_ints, wild_floats),
        st.builds(FaultStatus, wild_ints, wild_ints, wild_ints, wild_ints, st.booleans(),
                  wild_floats),
        st.builds(FaultEstimate, wild_ints, wild_ints, wild_floats),
        st.builds(FaultConfidence, wild_ints, wild_ints, wild_floats | floats(-0.1, 1.1)),
        st.builds(MachineStatus, wild_ints, st.booleans()),
        st.builds(FaultInject, wild_ints, st.integers(-1, 3), wild_floats,
                  st.none() | wild_floats, st.integers(-1, 256), st.integers(-1, 2**24)),
        st.builds(NodeStatus, wild_ints, wild_ints, wild_ints, st.booleans(), st.booleans(),
                  st.builds(RejectCounts, *[st.integers(-2, 600)] * 5)),
    )
)
def test_encode_succeeds_exactly_when_decode_accepts(msg: Any) -> None:
    try:
        arbitration_id, data = CODEC.encode(msg)
    except EncodeRangeError:
        return
    assert not isinstance(CODEC.decode(arbitration_id, data), Rejected)


# --- fast paths identical to cantools ----------------------------------------------


def _cantools_e2e_encode(name: str, signals: dict[str, float]) -> bytes:
    message = DB.get_message_by_name(name)
    data = bytes(message.encode({"Crc": 0, **signals}, strict=True))
    crc = compute_profile2_crc(data, DATA_IDS[name][int(signals["Counter"])])
    assert crc is not None
    return bytes([crc]) + data[1:]


@given(sensor_data)
@example(SensorData(0, NodeState.NOT_READY, -0.12, 0.0, 0.0))
@example(SensorData(15, NodeState.FAULT_DISABLED, 0.12, 1e7, 1e7))
@example(SensorData(1, NodeState.ACTIVE, 5e-7, 500.0, 1500.0))
def test_sensor_fast_encode_equals_cantools(msg: SensorData) -> None:
    expected = _cantools_e2e_encode("SENSOR_DATA", {
        "Counter": msg.counter, "NodeState": int(msg.node_state),
        "ReferenceMark": int(msg.reference_mark), "Position": msg.position_m,
        "P1": msg.p1_pa, "P2": msg.p2_pa,
    })
    assert CODEC.encode(msg) == (0x181, expected)


@given(valve_commands)
@example(ValveCommand(0, 0, ControlWord.DISABLE, -1.0))
@example(ValveCommand(15, 15, ControlWord.RESET_FAULT, 1.0))
@example(ValveCommand(3, 2, ControlWord.ACTIVE, 2.0**-15))
def test_command_fast_encode_equals_cantools(msg: ValveCommand) -> None:
    expected = _cantools_e2e_encode("VALVE_CMD", {
        "Counter": msg.counter, "SensorCounter": msg.sensor_counter,
        "ControlWord": int(msg.control_word), "SpoolSetpoint": msg.spool_setpoint,
    })
    assert CODEC.encode(msg) == (0x201, expected)


def _same_value(ours: float, reference: float) -> bool:
    """Equal, or one ulp apart (cantools multiplies by the inexact scale)."""
    return abs(ours - reference) <= math.ulp(reference)


@given(
    counter=counters, state=st.integers(0, 7), position=st.integers(-120000, 120000),
    p1=st.integers(0, 10000), p2=st.integers(0, 10000),
)
def test_sensor_fast_decode_equals_cantools(
    counter: int, state: int, position: int, p1: int, p2: int
) -> None:
    data = raw_frame("SENSOR_DATA", Counter=counter, NodeState=state, Position=position,
                     P1=p1, P2=p2)
    ref = reference_decode("SENSOR_DATA", data)
    ours = CODEC.decode(0x181, data)
    assert isinstance(ours, SensorData)
    assert (ours.counter, ours.node_state) == (ref["Counter"], ref["NodeState"])
    assert _same_value(ours.position_m, ref["Position"])
    assert (ours.p1_pa, ours.p2_pa) == (ref["P1"], ref["P2"])
    assert CODEC.encode(ours)[1] == data


@given(
    counter=counters, sensor_counter=counters, word=st.integers(0, 3),
    spool=st.integers(-16384, 16384), padding=st.integers(0, 15),
)
def test_command_fast_decode_equals_cantools(
    counter: int, sensor_counter: int, word: int, spool: int, padding: int
) -> None:
    data = bytearray(raw_frame("VALVE_CMD", Counter=counter, SensorCounter=sensor_counter,
                               ControlWord=word, SpoolSetpoint=spool))
    data[2] |= padding << 4  # unused bits 20..23 are ignored, as by cantools
    frame = with_crc("VALVE_CMD", bytes(data))
    ref = reference_decode("VALVE_CMD", frame)
    ours = CODEC.decode(0x201, frame)
    assert isinstance(ours, ValveCommand)
    assert (ours.counter, ours.sensor_counter, ours.control_word) == (
        ref["Counter"], ref["SensorCounter"], ref["ControlWord"])
    assert ours.spool_setpoint == ref["SpoolSetpoint"]
