"""The contract of the active standstill tests: FAULT_STATUS.TestState, FAULT_ESTIMATE.TestKind,
FAULT_CONFIDENCE and the machine's MACHINE_STATUS, read and written by cantools as by the
codec; a log's DBC from before them encodes the fault frames as it always did."""

import pytest
from support.codec_cases import CODEC, DB, dbc_text_before_the_tests, raw_frame, reference_decode

from dbc.codec import Codec
from dbc.e2e import DATA_IDS
from dbc.messages import (
    AccommodationState,
    DetectedClass,
    FaultConfidence,
    FaultEstimate,
    FaultStatus,
    IsolatedFault,
    MachineStatus,
    Rejected,
    RejectReason,
    StandstillTest,
    TestState,
)
from dbc.receiver import Receiver


def _layout(message: str) -> dict[str, tuple[int, int]]:
    return {s.name: (s.start, s.length) for s in DB.get_message_by_name(message).signals}


def test_the_new_signals_sit_in_the_bits_that_were_free() -> None:
    status, estimate = _layout("FAULT_STATUS"), _layout("FAULT_ESTIMATE")
    assert status["TestState"] == (28, 3) and status["DetectionTime"] == (32, 32)
    assert estimate["TestKind"] == (12, 4) and estimate["IsolatedFault"] == (16, 8)
    assert _layout("MACHINE_STATUS") == {"Crc": (0, 8), "Counter": (8, 4), "TestPermit": (12, 1)}
    assert _layout("FAULT_CONFIDENCE") == {"Crc": (0, 8), "Counter": (8, 4),
                                           "IsolatedFault": (16, 8), "Confidence": (24, 8)}
    machine = DB.get_message_by_name("MACHINE_STATUS")
    assert machine.senders == ["MACHINE"] and machine.cycle_time == 10
    assert DB.get_message_by_name("FAULT_CONFIDENCE").cycle_time == 100


@pytest.mark.parametrize("state", list(TestState))
def test_test_state_and_kind_round_trip_through_cantools(state: TestState) -> None:
    kind = StandstillTest(int(state) % len(StandstillTest))
    status = FaultStatus(3, DetectedClass.LEAKAGE, IsolatedFault.INTERNAL_LEAKAGE,
                         AccommodationState.OFF, True, 1.5, state)
    frame_id, data = CODEC.encode(status)
    assert reference_decode("FAULT_STATUS", data)["TestState"] == state
    assert CODEC.decode(frame_id, data) == status
    estimate = FaultEstimate(4, IsolatedFault.INTERNAL_LEAKAGE, 0.5, 0.0, kind)
    frame_id, data = CODEC.encode(estimate)
    assert reference_decode("FAULT_ESTIMATE", data)["TestKind"] == kind
    assert CODEC.decode(frame_id, data) == estimate


def test_an_undefined_test_kind_is_out_of_range() -> None:
    got = CODEC.decode(0x290, raw_frame("FAULT_ESTIMATE", TestKind=6))
    assert isinstance(got, Rejected) and got.reason is RejectReason.RANGE


def test_the_machine_status_is_protected_and_its_counter_checked() -> None:
    rx = Receiver(CODEC, {"MACHINE_STATUS"})
    frames = [CODEC.encode(MachineStatus(k, k != 2)) for k in range(4)]
    assert [rx.receive(*f) for f in frames] == [MachineStatus(k, k != 2) for k in range(4)]
    repeated = rx.receive(*frames[3])
    assert isinstance(repeated, Rejected) and repeated.reason is RejectReason.COUNTER
    frame_id, data = frames[0]
    corrupt = rx.receive(frame_id, bytes([data[0], data[1] ^ 0x10]))
    assert isinstance(corrupt, Rejected) and corrupt.reason is RejectReason.CRC
    assert rx.counts.crc == 1 and rx.counts.counter == 1
    assert len(DATA_IDS["MACHINE_STATUS"]) == 16


def test_confidence_is_half_percent_steps_in_zero_to_one() -> None:
    frame_id, data = CODEC.encode(FaultConfidence(1, IsolatedFault.CONTAMINATION_AIR, 0.8125))
    decoded = CODEC.decode(frame_id, data)
    assert decoded == FaultConfidence(1, IsolatedFault.CONTAMINATION_AIR, 0.81)
    assert reference_decode("FAULT_CONFIDENCE", data)["Confidence"] == pytest.approx(0.81)


def test_a_dbc_from_before_the_tests_encodes_the_fault_frames_as_before() -> None:
    old = Codec.from_dbc_text(dbc_text_before_the_tests())
    assert not old.has_message("MACHINE_STATUS") and not old.has_message("FAULT_CONFIDENCE")
    status = FaultStatus(5, DetectedClass.SENSOR, IsolatedFault.P1_SENSOR_BIAS,
                         AccommodationState.ACTIVE, True, 2.25)
    estimate = FaultEstimate(6, IsolatedFault.P1_SENSOR_BIAS, 4e4, 0.001)
    # NONE is all zero bits: the new contract's frames of a run without tests are the old ones
    assert old.encode(status) == CODEC.encode(status)
    assert old.encode(estimate) == CODEC.encode(estimate)
    # a test state the old DBC cannot carry is left out, and reads back as NONE
    frame_id, data = old.encode(FaultStatus(5, DetectedClass.SENSOR, IsolatedFault.P1_SENSOR_BIAS,
                                            AccommodationState.ACTIVE, True, 2.25,
                                            TestState.RUNNING))
    assert data == CODEC.encode(status)[1]
    assert old.decode(frame_id, data) == status
    frame_id, data = old.encode(FaultEstimate(6, IsolatedFault.P1_SENSOR_BIAS, 4e4, 0.001,
                                              StandstillTest.NULL_HOLD))
    assert old.decode(frame_id, data) == estimate
