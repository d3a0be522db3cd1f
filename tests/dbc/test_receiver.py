"""dbc.codec and dbc.receiver on bad input: decode never raises, each rejection reason, the
receiver's counter check and reject counts."""

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.codec_cases import (
    ALL_NAMES,
    CODEC,
    DB,
    MESSAGE_TYPES,
    raw_frame,
    with_crc,
)

from dbc.e2e import DATA_IDS, E2EStatus
from dbc.messages import (
    CommFault,
    ControllerKind,
    FaultInjectAck,
    FaultKind,
    FaultReaction,
    InjectAction,
    InjectResult,
    IsolatedFault,
    NodeState,
    NodeStatus,
    RejectCounts,
    Rejected,
    RejectReason,
    SensorData,
    ServiceState,
    ServiceStatus,
)
from dbc.receiver import Receiver

# --- decode never raises -----------------------------------------------------------

known_ids = st.sampled_from([m.frame_id for m in DB.messages])
any_ids = st.one_of(known_ids, st.integers(0, 0x7FF), st.integers(0, 0x1FFFFFFF), st.integers())
DECODED_TYPES = (*MESSAGE_TYPES, Rejected)


@pytest.mark.slow
@settings(max_examples=500)
@given(
    arbitration_id=any_ids, data=st.binary(max_size=64), is_extended=st.booleans(),
    is_remote=st.booleans(), is_error=st.booleans(),
)
def test_decode_never_raises(
    arbitration_id: int, data: bytes, is_extended: bool, is_remote: bool, is_error: bool
) -> None:
    result = CODEC.decode(arbitration_id, data, is_extended=is_extended, is_remote=is_remote,
                          is_error=is_error)
    assert isinstance(result, DECODED_TYPES)


def _right_length_frames() -> st.SearchStrategy[tuple[int, bytes]]:
    def frames(name: str) -> st.SearchStrategy[tuple[int, bytes]]:
        message = DB.get_message_by_name(name)
        payloads = st.binary(min_size=message.length, max_size=message.length)
        if name in DATA_IDS:
            payloads = payloads.map(lambda d: with_crc(name, d))
        return payloads.map(lambda d: (message.frame_id, d))

    return st.sampled_from(ALL_NAMES).flatmap(frames)


@pytest.mark.slow
@settings(max_examples=1000)
@given(_right_length_frames())
def test_random_frames_with_valid_crc_decode_or_are_out_of_range(frame: tuple[int, bytes]) -> None:
    arbitration_id, data = frame
    for buffer in (data, bytearray(data), memoryview(data)):
        result = CODEC.decode(arbitration_id, buffer)
        if isinstance(result, Rejected):
            assert result.reason is RejectReason.RANGE, result
        else:
            again_id, again = CODEC.encode(result)
            assert again_id == arbitration_id
            assert CODEC.decode(again_id, again) == result


@given(
    frames=st.lists(
        st.tuples(any_ids, st.binary(max_size=64), st.booleans(), st.booleans(), st.booleans())
        | _right_length_frames().map(lambda f: (*f, False, False, False)),
        max_size=30,
    ),
    accept=st.sets(st.sampled_from(ALL_NAMES)),
)
def test_receive_never_raises_and_counts_every_rejection(
    frames: list[tuple[int, bytes, bool, bool, bool]], accept: set[str]
) -> None:
    receiver = Receiver(CODEC, accept)
    rejected = 0
    for arbitration_id, data, ext, rtr, err in frames:
        result = receiver.receive(arbitration_id, data, is_extended=ext, is_remote=rtr,
                                  is_error=err)
        assert isinstance(result, DECODED_TYPES)
        rejected += isinstance(result, Rejected)
    assert sum(receiver.reason_counts.values()) == rejected
    counts = receiver.counts
    assert sum(getattr(counts, f.name) for f in dataclasses.fields(counts)) == rejected


# --- each rejection reason from a crafted frame ------------------------------------

GOOD_SENSOR = CODEC.encode(SensorData(5, NodeState.ACTIVE, 0.01, 2e6, 1e6))[1]


def reason(arbitration_id: int, data: bytes, **flags: bool) -> RejectReason | None:
    result = CODEC.decode(arbitration_id, data, **flags)
    return result.reason if isinstance(result, Rejected) else None


def test_good_frame_is_accepted() -> None:
    assert reason(0x181, GOOD_SENSOR) is None


def test_bad_crc() -> None:
    assert reason(0x181, bytes([GOOD_SENSOR[0] ^ 1]) + GOOD_SENSOR[1:]) is RejectReason.CRC
    flipped = bytearray(GOOD_SENSOR)
    flipped[5] ^= 0x10
    assert reason(0x181, bytes(flipped)) is RejectReason.CRC
    _, status = CODEC.encode(ServiceStatus(1, ServiceState.RUNNING, CommFault.OK,
                                           ControllerKind.ARC, RejectCounts()))
    assert reason(0x710, bytes([status[0] ^ 0x80]) + status[1:]) is RejectReason.CRC


def test_frame_of_one_message_under_another_id_fails_crc() -> None:
    _, node = CODEC.encode(NodeStatus(2, NodeState.ACTIVE, FaultReaction.NONE, False, True,
                                      RejectCounts()))
    assert reason(0x710, node) is RejectReason.CRC


@pytest.mark.parametrize(("arbitration_id", "data"), [
    (0x181, GOOD_SENSOR[:7]), (0x181, GOOD_SENSOR + b"\x00"), (0x181, b""),
    (0x201, GOOD_SENSOR), (0x6E2, b"\x01\x00\x00\x00"), (0x090, bytes(64)),
])
def test_wrong_length(arbitration_id: int, data: bytes) -> None:
    assert reason(arbitration_id, data) is RejectReason.LENGTH


def test_pressure_above_10_mpa_with_correct_crc_is_range() -> None:
    assert reason(0x181, raw_frame("SENSOR_DATA", P1=10001)) is RejectReason.RANGE
    assert reason(0x181, raw_frame("SENSOR_DATA", P1=10000)) is None
    assert reason(0x181, raw_frame("SENSOR_DATA", P2=16383)) is RejectReason.RANGE


@pytest.mark.parametrize(("name", "raw"), [
    ("SENSOR_DATA", {"Position": 120001}),
    ("SENSOR_DATA", {"Position": -120001}),
    ("VALVE_CMD", {"SpoolSetpoint": 16385}),
    ("VALVE_CMD", {"ControlWord": 4}),
    ("FAULT_STATUS", {"IsolatedFault": max(IsolatedFault) + 1}),
    ("FAULT_STATUS", {"Accommodation": 4}),
    ("FAULT_ESTIMATE", {"SizeEstimate": math.nan}),
    ("FAULT_ESTIMATE", {"SizeEstimate": math.inf}),
    ("NODE_STATUS", {"FaultReaction": 3}),
    ("SERVICE_STATUS", {"Controller": 3}),
    ("FAULT_INJECT", {"FaultKind": 0}),
    ("FAULT_INJECT", {"FaultKind": max(FaultKind) + 1}),
    ("FAULT_INJECT", {"FaultKind": 2, "BulkModulus": 0}),
    ("FAULT_INJECT", {"FaultKind": 1, "Action": 3}),
    ("FAULT_INJECT_ACK", {"FaultKind": 1, "Result": 7}),
])
def test_undefined_or_out_of_range_values_are_range(name: str, raw: dict[str, float]) -> None:
    defaults = {"FaultKind": 1} if name.startswith("FAULT_INJECT") else {}
    assert reason(CODEC.frame_id(name), raw_frame(name, **{**defaults, **raw})) is (
        RejectReason.RANGE
    )


def test_unknown_extended_remote_and_error_frames() -> None:
    assert reason(0x7FF, GOOD_SENSOR) is RejectReason.UNKNOWN_ID
    assert reason(0x181, GOOD_SENSOR, is_extended=True) is RejectReason.UNKNOWN_ID
    assert reason(0x181, b"", is_remote=True) is RejectReason.OTHER
    assert reason(0x181, GOOD_SENSOR, is_error=True) is RejectReason.OTHER


# --- receiver ----------------------------------------------------------------------


def sensor_frame(counter: int) -> bytes:
    return CODEC.encode(SensorData(counter, NodeState.ACTIVE, 0.0, 1e6, 1e6))[1]


def test_receiver_rejects_repeated_counter() -> None:
    rx = Receiver(CODEC, {"SENSOR_DATA"})
    assert isinstance(rx.receive(0x181, sensor_frame(3)), SensorData)
    assert rx.status("SENSOR_DATA") is E2EStatus.INITIAL
    result = rx.receive(0x181, sensor_frame(3))
    assert isinstance(result, Rejected)
    assert result.reason is RejectReason.COUNTER
    assert rx.status("SENSOR_DATA") is E2EStatus.REPEATED
    assert rx.counts == RejectCounts(counter=1)


def test_receiver_counter_jump_then_resync() -> None:
    rx = Receiver(CODEC, {"SENSOR_DATA"}, max_delta=3)
    assert isinstance(rx.receive(0x181, sensor_frame(14)), SensorData)
    assert isinstance(rx.receive(0x181, sensor_frame(1)), SensorData)  # 14 -> 1: 2 lost
    assert rx.status("SENSOR_DATA") is E2EStatus.OK_SOME_LOST
    jump = rx.receive(0x181, sensor_frame(7))  # 1 -> 7: beyond max_delta, ahead
    assert isinstance(jump, Rejected)
    assert jump.reason is RejectReason.COUNTER
    assert isinstance(rx.receive(0x181, sensor_frame(8)), SensorData)
    assert rx.status("SENSOR_DATA") is E2EStatus.OK
    stale = rx.receive(0x181, sensor_frame(6))  # an old frame: rejected, reference kept
    assert isinstance(stale, Rejected) and stale.reason is RejectReason.COUNTER
    assert isinstance(rx.receive(0x181, sensor_frame(9)), SensorData)
    assert rx.status("SENSOR_DATA") is E2EStatus.OK
    assert rx.counts == RejectCounts(counter=2)


def test_receiver_reset_after_timeout() -> None:
    rx = Receiver(CODEC, {"SENSOR_DATA", "VALVE_CMD"})
    rx.receive(0x181, sensor_frame(3))
    rx.reset("SENSOR_DATA")
    assert rx.status("SENSOR_DATA") is None
    assert isinstance(rx.receive(0x181, sensor_frame(3)), SensorData)
    assert rx.status("SENSOR_DATA") is E2EStatus.INITIAL
    rx.reset()
    assert isinstance(rx.receive(0x181, sensor_frame(3)), SensorData)


def test_receiver_bad_frames_do_not_move_the_counter() -> None:
    rx = Receiver(CODEC, {"SENSOR_DATA"})
    rx.receive(0x181, sensor_frame(3))
    bad = sensor_frame(4)
    rx.receive(0x181, bytes([bad[0] ^ 1]) + bad[1:])
    assert isinstance(rx.receive(0x181, sensor_frame(4)), SensorData)
    assert rx.status("SENSOR_DATA") is E2EStatus.OK


def test_receiver_counts_every_reason() -> None:
    rx = Receiver(CODEC, {"SENSOR_DATA", "FAULT_INJECT"})
    rx.receive(0x181, sensor_frame(0))
    rx.receive(0x181, sensor_frame(0))                          # COUNTER
    rx.receive(0x181, sensor_frame(1)[:5])                      # LENGTH
    rx.receive(0x181, bytes([sensor_frame(1)[0] ^ 1]) + sensor_frame(1)[1:])  # CRC
    rx.receive(0x181, raw_frame("SENSOR_DATA", Counter=1, P1=12000))  # RANGE
    rx.receive(0x6E1, raw_frame("FAULT_INJECT", FaultKind=0))   # RANGE
    rx.receive(0x201, b"\x00" * 5)                              # OTHER: not accepted
    rx.receive(0x123, b"")                                      # UNKNOWN_ID -> other
    rx.receive(0x181, sensor_frame(1), is_error=True)           # OTHER
    assert rx.reason_counts == {
        RejectReason.UNKNOWN_ID: 1, RejectReason.LENGTH: 1, RejectReason.CRC: 1,
        RejectReason.COUNTER: 1, RejectReason.RANGE: 2, RejectReason.OTHER: 2,
    }
    assert rx.counts == RejectCounts(crc=1, counter=1, length=1, range=2, other=3)


def test_receiver_non_e2e_messages_have_no_counter_check() -> None:
    rx = Receiver(CODEC, {"FAULT_INJECT_ACK"})
    frame = CODEC.encode(FaultInjectAck(FaultKind.P1_STUCK, InjectAction.INJECT,
                                        InjectResult.ACCEPTED, 3, 1 << 8))
    assert isinstance(rx.receive(*frame), FaultInjectAck)
    assert isinstance(rx.receive(*frame), FaultInjectAck)
    assert rx.counts == RejectCounts()


def test_receiver_unknown_name() -> None:
    with pytest.raises(KeyError):
        Receiver(CODEC, {"NO_SUCH_MESSAGE"})


def test_reject_counts_from_reasons() -> None:
    counts = RejectCounts.from_reasons({
        RejectReason.UNKNOWN_ID: 2, RejectReason.OTHER: 3, RejectReason.CRC: 4,
        RejectReason.LENGTH: 5, RejectReason.RANGE: 6, RejectReason.COUNTER: 7,
    })
    assert counts == RejectCounts(crc=4, counter=7, length=5, range=6, other=5)
