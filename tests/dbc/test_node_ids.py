"""The DBC profile's node-addressed ids (dbc.database.node_database): every message of axis N
is its node-1 id plus NodeIdStride x (N - 1); the 15 node ids never share an id; node 1 is
the contract unchanged; E2E data ids follow the frame's own id."""

import pytest

from dbc.codec import Codec
from dbc.database import NODE_IDS, contract_frame_id
from dbc.e2e import derive_data_ids
from dbc.messages import ControlWord, Rejected, RejectReason, ValveCommand

CODECS = {n: Codec.for_node(n) for n in NODE_IDS}


def test_ids_follow_the_node_id_with_each_message_s_stride() -> None:
    for n, codec in CODECS.items():
        for m in codec.database.messages:
            stride = 2 if m.name.startswith("FAULT_INJECT") else 1
            assert m.frame_id == contract_frame_id(m.name) + stride * (n - 1)
    assert CODECS[3].frame_id("SENSOR_DATA") == 0x183 and CODECS[3].frame_id("VALVE_CMD") == 0x203
    assert CODECS[3].frame_id("FAULT_INJECT") == 0x6E5
    assert CODECS[3].frame_id("FAULT_INJECT_ACK") == 0x6E6


def test_no_two_nodes_share_an_id_and_node_1_is_the_contract() -> None:
    ids = [i for c in CODECS.values() for i in c.frame_ids()]
    assert len(ids) == len(set(ids)) == 15 * len(CODECS[1].frame_ids())
    assert CODECS[1].dbc_text == Codec().dbc_text
    assert Codec.from_dbc_text(CODECS[7].dbc_text).frame_ids() == CODECS[7].frame_ids()


@pytest.mark.parametrize("node_id", [0, 16, 127])
def test_a_node_id_outside_the_profile_is_refused(node_id: int) -> None:
    with pytest.raises(ValueError, match=r"outside 1\.\.15"):
        Codec.for_node(node_id)


def test_another_axis_s_frame_is_not_this_axis_s() -> None:
    """A command of axis 2 is unknown to axis 1's codec; re-sent under axis 1's id it fails
    the CRC (its data ids are axis 2's)."""
    cmd = ValveCommand(3, 5, ControlWord.ACTIVE, 0.125)
    frame_id, payload = CODECS[2].encode(cmd)
    assert CODECS[2].decode(frame_id, payload) == cmd
    unknown = CODECS[1].decode(frame_id, payload)
    assert isinstance(unknown, Rejected) and unknown.reason is RejectReason.UNKNOWN_ID
    masquerade = CODECS[1].decode(CODECS[1].frame_id("VALVE_CMD"), payload)
    assert isinstance(masquerade, Rejected) and masquerade.reason is RejectReason.CRC


def test_no_two_protected_frames_of_any_axes_share_a_data_id() -> None:
    """E2E data ids per frame id: for every counter, the protected frames of all 15 axes
    (MACHINE_STATUS and FAULT_CONFIDENCE among them) have distinct data ids, so a frame
    whose id was corrupted into another protected id of the bus fails its CRC."""
    protected = [c.frame_id(m.name) for c in CODECS.values() for m in c.database.messages
                 if c.is_e2e(m.name)]
    assert len(protected) == 15 * 9
    for k in range(16):
        ids = [derive_data_ids(frame_id)[k] for frame_id in protected]
        assert len(set(ids)) == len(ids), k


def test_the_machine_s_permission_and_the_confidence_follow_the_node_id() -> None:
    """MACHINE_STATUS is the service node's (0x10) RPDO1-like 0x210, FAULT_CONFIDENCE its
    TPDO4-like 0x490; both move by one per axis, next to the service's other frames."""
    assert [CODECS[n].frame_id("MACHINE_STATUS") for n in (1, 2, 15)] == [0x210, 0x211, 0x21E]
    assert [CODECS[n].frame_id("FAULT_CONFIDENCE") for n in (1, 2, 15)] == [0x490, 0x491, 0x49E]
    assert CODECS[15].frame_id("VALVE_CMD") < CODECS[1].frame_id("MACHINE_STATUS")
    assert CODECS[15].frame_id("MACHINE_STATUS") < CODECS[1].frame_id("SUPPLY_DATA")
