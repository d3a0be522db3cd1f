"""Tests of dbc.e2e: CRC-8/AUTOSAR profile 2, data-ID lists, alive counters."""

import pytest
from cantools.autosar.end_to_end import compute_profile2_crc
from hypothesis import given
from hypothesis import strategies as st

from dbc.e2e import (
    DATA_IDS,
    E2E_FRAME_IDS,
    CounterRx,
    CounterTx,
    E2EStatus,
    crc8_autosar,
    crc8_autosar_profile2,
    derive_data_ids,
)

# --- CRC ---------------------------------------------------------------------------


def test_crc8_autosar_check_value() -> None:
    """The catalogue check value of CRC-8/AUTOSAR ("123456789" -> 0xDF)."""
    assert crc8_autosar(b"123456789") == 0xDF


@given(payload=st.binary(min_size=2, max_size=8), data_id=st.integers(0, 255))
def test_profile2_crc_equals_cantools(payload: bytes, data_id: int) -> None:
    assert crc8_autosar_profile2(payload, data_id) == compute_profile2_crc(payload, data_id)


@given(payload=st.binary(min_size=2, max_size=8), data_id=st.integers(0, 255))
def test_profile2_crc_ignores_byte0_and_accepts_buffers(payload: bytes, data_id: int) -> None:
    expected = crc8_autosar_profile2(payload, data_id)
    other = bytes([payload[0] ^ 0xFF]) + payload[1:]
    assert crc8_autosar_profile2(other, data_id) == expected
    assert crc8_autosar_profile2(bytearray(payload), data_id) == expected
    assert crc8_autosar_profile2(memoryview(payload), data_id) == expected


@pytest.mark.parametrize("data_id", [-1, 256])
def test_profile2_crc_rejects_non_byte_data_id(data_id: int) -> None:
    with pytest.raises(ValueError):
        crc8_autosar_profile2(b"\x00\x01", data_id)


def test_profile2_crc_detects_single_bit_errors() -> None:
    payload = bytes(range(8))
    crc = crc8_autosar_profile2(payload, 0x42)
    for bit in range(8, 64):
        flipped = bytearray(payload)
        flipped[bit // 8] ^= 1 << (bit % 8)
        assert crc8_autosar_profile2(flipped, 0x42) != crc


# --- data IDs ----------------------------------------------------------------------


def test_data_id_lists_have_sixteen_distinct_bytes() -> None:
    assert set(DATA_IDS) == {
        "SENSOR_DATA", "VALVE_CMD", "SUPPLY_DATA", "NODE_STATUS", "SERVICE_STATUS",
        "FAULT_STATUS", "FAULT_ESTIMATE", "FAULT_CONFIDENCE", "MACHINE_STATUS",
    }
    for ids in DATA_IDS.values():
        assert len(ids) == 16
        assert len(set(ids)) == 16
        assert all(0 <= i <= 255 for i in ids)


def test_data_ids_follow_documented_derivation() -> None:
    for name, frame_id in E2E_FRAME_IDS.items():
        expected = tuple(crc8_autosar((frame_id * 16 + k).to_bytes(2, "little")) for k in range(16))
        assert DATA_IDS[name] == expected == derive_data_ids(frame_id)


def test_data_ids_differ_between_messages_for_every_counter() -> None:
    for k in range(16):
        per_message = [ids[k] for ids in DATA_IDS.values()]
        assert len(set(per_message)) == len(per_message)


# --- sender counter ----------------------------------------------------------------


def test_counter_tx_counts_and_wraps() -> None:
    tx = CounterTx()
    assert [tx.next() for _ in range(18)] == [*range(16), 0, 1]
    assert tx.peek == 2


def test_counter_tx_start() -> None:
    tx = CounterTx(15)
    assert [tx.next(), tx.next()] == [15, 0]
    with pytest.raises(ValueError):
        CounterTx(16)


# --- receiver counter --------------------------------------------------------------


def test_counter_rx_first_frame_is_initial_then_ok() -> None:
    rx = CounterRx()
    assert rx.last is None
    assert rx.check(7) is E2EStatus.INITIAL
    assert rx.check(8) is E2EStatus.OK
    assert rx.last == 8


def test_counter_rx_wraps_15_to_0() -> None:
    rx = CounterRx()
    rx.check(14)
    assert rx.check(15) is E2EStatus.OK
    assert rx.check(0) is E2EStatus.OK
    assert rx.check(1) is E2EStatus.OK


@pytest.mark.parametrize(("last", "counter"), [(3, 5), (3, 6), (14, 0), (14, 1), (15, 2)])
def test_counter_rx_some_lost(last: int, counter: int) -> None:
    rx = CounterRx(max_delta=3)
    rx.check(last)
    assert rx.check(counter) is E2EStatus.OK_SOME_LOST
    assert rx.check((counter + 1) % 16) is E2EStatus.OK


def test_counter_rx_repeated_is_rejected_and_keeps_reference() -> None:
    rx = CounterRx()
    rx.check(4)
    assert rx.check(4) is E2EStatus.REPEATED
    assert rx.check(4) is E2EStatus.REPEATED
    assert rx.last == 4
    assert rx.check(5) is E2EStatus.OK


@pytest.mark.parametrize(("last", "counter"), [(3, 7), (15, 3), (0, 7), (9, 0)])
def test_counter_rx_wrong_sequence_then_resync(last: int, counter: int) -> None:
    """A jump ahead beyond max_delta: rejected, and the reference for what follows."""
    rx = CounterRx(max_delta=3)
    rx.check(last)
    assert rx.check(counter) is E2EStatus.WRONG_SEQUENCE
    assert rx.last == counter
    assert rx.check((counter + 1) % 16) is E2EStatus.OK


@pytest.mark.parametrize(("last", "counter"), [(3, 2), (0, 8), (5, 0), (1, 9)])
def test_counter_rx_old_frame_is_rejected_and_keeps_reference(last: int, counter: int) -> None:
    """A frame up to 8 behind (delayed, reordered, replayed) does not resynchronise: the
    next fresh frame is OK (no loss seen)."""
    rx = CounterRx(max_delta=3)
    rx.check(last)
    assert rx.check(counter) is E2EStatus.WRONG_SEQUENCE
    assert rx.last == last
    assert rx.check((last + 1) % 16) is E2EStatus.OK


def test_counter_rx_max_delta() -> None:
    rx = CounterRx(max_delta=1)
    rx.check(0)
    assert rx.check(2) is E2EStatus.WRONG_SEQUENCE
    wide = CounterRx(max_delta=15)
    wide.check(0)
    assert wide.check(15) is E2EStatus.OK_SOME_LOST
    for bad in (0, 16):
        with pytest.raises(ValueError):
            CounterRx(max_delta=bad)


def test_counter_rx_reset() -> None:
    rx = CounterRx()
    rx.check(3)
    rx.reset()
    assert rx.last is None
    assert rx.check(3) is E2EStatus.INITIAL


def test_counter_rx_rejects_invalid_counter() -> None:
    with pytest.raises(ValueError):
        CounterRx().check(16)


def test_status_accepted_flag() -> None:
    accepted = {s for s in E2EStatus if s.accepted}
    assert accepted == {E2EStatus.INITIAL, E2EStatus.OK, E2EStatus.OK_SOME_LOST}


@given(start=st.integers(0, 15), n=st.integers(1, 60))
def test_tx_rx_consecutive_frames_are_all_ok(start: int, n: int) -> None:
    tx, rx = CounterTx(start), CounterRx()
    statuses = [rx.check(tx.next()) for _ in range(n)]
    assert statuses[0] is E2EStatus.INITIAL
    assert all(s is E2EStatus.OK for s in statuses[1:])


@given(
    max_delta=st.integers(1, 15),
    counters=st.lists(st.integers(0, 15), min_size=1, max_size=40),
)
def test_counter_rx_matches_reference_model(max_delta: int, counters: list[int]) -> None:
    rx = CounterRx(max_delta)
    last: int | None = None
    for c in counters:
        if last is None:
            expected = E2EStatus.INITIAL
        else:
            delta = (c - last) % 16
            expected = (
                E2EStatus.REPEATED if delta == 0
                else E2EStatus.OK if delta == 1
                else E2EStatus.OK_SOME_LOST if delta <= max_delta
                else E2EStatus.WRONG_SEQUENCE
            )
        assert rx.check(c) is expected
        behind = last is not None and max_delta < (c - last) % 16 and (c - last) % 16 >= 8
        if expected is not E2EStatus.REPEATED and not behind:
            last = c
