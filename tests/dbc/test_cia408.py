"""The CiA 408 contract: the shipped EDS, the device state machine's words, the scaling."""

import pytest

from dbc import cia408 as co


def test_the_shipped_eds_is_a_cia408_device_with_the_documented_pdos() -> None:
    od = co.load_dictionary(5)
    assert od[co.DEVICE_TYPE].default & 0xFFFF == co.DEVICE_PROFILE
    assert od[co.TPDO1_COMM][1].default == 0x185 and od[co.RPDO1_COMM][1].default == 0x205
    tpdo1, tpdo2 = co.pdo_layout(od, co.TPDO1_MAP), co.pdo_layout(od, co.TPDO2_MAP)
    assert tpdo1.entries == ((co.STATUS_WORD, 0), (co.SPOOL_ACTUAL, 1), (co.POSITION_ACTUAL, 1))
    assert tpdo1.struct.size == 8 and tpdo2.struct.size == 8
    assert co.pdo_layout(od, co.RPDO1_MAP).struct.size == 4
    assert co.pdo_layout(od, co.TPDO3_MAP).struct.size == 4
    assert co.scaling_from(od, co.POSITION_ACTUAL) == co.Scaling(co.UNIT_METRE, -6)


def test_node_ids_outside_the_canopen_range_are_refused() -> None:
    for bad in (0, 128):
        with pytest.raises(ValueError, match=r"outside 1\.\.127"):
            co.load_dictionary(bad)


def test_a_mapping_longer_than_eight_bytes_is_refused() -> None:
    od = co.load_dictionary(1)
    with pytest.raises(ValueError, match="max 8"):
        co.pdo_layout(od, co.TPDO1_MAP, (0x62100120, 0x62110120, 0x62120120))


@pytest.mark.parametrize("state", list(co.DeviceState))
def test_status_words_name_their_state_whatever_the_other_bits(state: co.DeviceState) -> None:
    for deviation in (False, True):
        for mark in (False, True):
            assert co.state_of(co.status_word(state, deviation, mark)) is state


def test_status_bits_that_name_no_state() -> None:
    assert co.state_of(0b0101) is None


def test_control_words_request_what_the_profile_says() -> None:
    # bits M H D: xx1 DISABLED, x11 HOLD, 111 ACTIVE; without D: DISABLED
    assert co.requested(0b001) is co.Request.DISABLED
    assert co.requested(0b011) is co.Request.HOLD
    assert co.requested(0b111) is co.Request.ACTIVE
    assert co.requested(0b110) is co.Request.DISABLED
    for r in co.Request:
        assert co.requested(co.control_word(r)) is r
        assert co.control_word(r, reset=True) & co.BIT_R


def test_spool_scaling_round_trips_and_clamps() -> None:
    assert co.spool_raw(1.0) == 16384 and co.spool_raw(-0.5) == -8192
    assert co.spool_raw(3.0) == 32767 and co.spool_raw(-3.0) == -32768
    for raw in (-16384, -1, 0, 1, 12345):
        assert co.spool_raw(co.spool_fraction(raw)) == raw


def test_transducer_scaling_is_raw_times_ten_to_the_prefix() -> None:
    s = co.Scaling(co.UNIT_METRE, -6)
    assert s.si(123456) == pytest.approx(0.123456)
    assert s.raw(0.0123455) == 12346  # rounded to the micrometre
    assert co.Scaling(co.UNIT_PASCAL, 0).raw(1e12) == (1 << 31) - 1
