"""The service's CiA 408 profile: the boot sequence (canopen's master against the simulated
valve, checked frame by frame), its refusals, and the device port's cycle and state walk."""

import shutil
from pathlib import Path

import pytest

from dbc import cia408 as co
from dbc.frame import ReceivedFrame
from service.cia408_boot import BootError, LinkedNetwork, boot_valve
from service.cia408_device import CiA408Device
from service.config import DeviceConfig
from sim_node.cia408_valve import CiA408Valve
from sim_node.params import PlantConfig
from sim_node.simulator import Simulator

NID = 2


def _valve(plant: PlantConfig, eds: Path | None = None) -> CiA408Valve:
    v = CiA408Valve(Simulator(plant, 1), NID, eds_path=str(eds) if eds else None)
    v.boot()
    return v


def _boot(v: CiA408Valve, **kw: object) -> tuple[CiA408Device, LinkedNetwork]:
    net = LinkedNetwork(lambda cid, data: v.handle(v.t_s, cid, data))
    link = boot_valve(net, DeviceConfig(profile="cia408", node_id=NID, **kw))  # type: ignore[arg-type]
    return CiA408Device(link), net


def test_the_boot_sequence_frame_by_frame(plant: PlantConfig) -> None:
    v = _valve(plant)
    _, net = _boot(v)
    log = net.log
    # NMT reset node 2, answered by its boot-up message
    assert log[0] == ("master", (co.NMT_COB_ID, bytes([co.NMT_RESET_NODE, NID])))
    assert log[1] == ("peer", (co.HEARTBEAT_BASE + NID, b"\x00"))
    sdo = [(who, f) for who, f in log[2:-1]]
    # every SDO request is answered by exactly one response on the valve's channel
    assert all(who == "master" and f[0] == co.SDO_RX_BASE + NID for who, f in sdo[0::2])
    assert all(who == "peer" and f[0] == co.SDO_TX_BASE + NID for who, f in sdo[1::2])
    assert not any(f[1][0] == 0x80 for _, f in sdo[1::2])  # no abort
    # the first upload is 0x1000 (identity), answered with 408
    assert sdo[0][1][1][1:4] == bytes([0x00, 0x10, 0x00])
    assert int.from_bytes(sdo[1][1][1][4:8], "little") == 0x198
    # downloads are each read back: the valve holds the configuration
    assert v.node.sdo[co.DEVICE_MODE].raw == co.DEVICE_MODE_BUS
    assert v.node.sdo[co.PRODUCER_HEARTBEAT].raw == 50
    assert v.node.sdo[co.SYNC_COUNTER_OVERFLOW].raw == 16
    assert v.node.sdo[co.CONSUMER_HEARTBEAT][1].raw == (0x7F << 16) | 200
    assert v.node.sdo[co.SYNC_WINDOW].raw == 500 and v.sync_window_s == 0.0005  # half of 1 ms
    # and last, NMT start
    assert log[-1] == ("master", (co.NMT_COB_ID, bytes([co.NMT_START, NID])))
    assert v.nmt_state == "OPERATIONAL"


def test_the_synchronous_window_follows_the_cycle_and_is_optional(
        plant: PlantConfig, tmp_path: Path) -> None:
    """0x1007 is the configured fraction of the SYNC cycle; a valve whose dictionary has no
    0x1007 (it is optional in CiA 301) boots without it."""
    v = _valve(plant)
    dev, _ = _boot(v, cycle_s=0.002, sync_window_fraction=0.25)
    assert (co.SYNC_WINDOW, 0, 500) in dev.link.written and v.sync_window_s == 0.0005
    v = _valve(plant)
    _boot(v, sync_window_fraction=0.0)
    assert v.sync_window_s is None
    eds = tmp_path / "no1007.eds"
    text = co.EDS_PATH.read_text().replace("32=0x1007\n", "").replace(
        "SupportedObjects=32", "SupportedObjects=31")
    start = text.index("[1007]")
    eds.write_text(text[:start] + text[text.index("[1008]"):])
    v = _valve(plant, eds)
    dev, _ = _boot(v, dictionary=str(eds))  # the master's dictionary: that valve's EDS
    assert co.SYNC_WINDOW not in v.od and v.sync_window_s is None
    assert all(index != co.SYNC_WINDOW for index, _, _ in dev.link.written)
    assert v.nmt_state == "OPERATIONAL"


def test_a_valve_of_another_product_is_refused(plant: PlantConfig, tmp_path: Path) -> None:
    eds = tmp_path / "other.eds"
    shutil.copy(co.EDS_PATH, eds)
    text = eds.read_text().replace("[1018sub2]\nParameterName=Product code\nObjectType=0x7\n"
                                   "DataType=0x0007\nAccessType=ro\nDefaultValue=0x00000408",
                                   "[1018sub2]\nParameterName=Product code\nObjectType=0x7\n"
                                   "DataType=0x0007\nAccessType=ro\nDefaultValue=0x00000636")
    eds.write_text(text)
    v = _valve(plant, eds)
    with pytest.raises(BootError, match="product code 0x00000636 differs"):
        _boot(v)
    assert v.nmt_state == "PRE-OPERATIONAL"  # never started


def test_a_dcf_as_the_dictionary_is_downloaded_before_the_services_own_settings(
        plant: PlantConfig, tmp_path: Path) -> None:
    """A DCF's ParameterValues are the commissioning values: the boot downloads each (read
    back), then its own settings, which win where both set an object."""
    dcf = tmp_path / "valve.dcf"
    text = co.EDS_PATH.read_text()
    for section, value in (("[6352]", 99), ("[1017]", 500)):  # monitor delay, heartbeat
        assert section in text
        text = text.replace(section, f"{section}\nParameterValue={value}", 1)
    dcf.write_text(text)
    v = _valve(plant)
    dev, _ = _boot(v, dictionary=str(dcf))
    assert v.node.sdo[co.SPOOL_MONITORING_DELAY_MS].raw == 99
    assert v.node.sdo[co.PRODUCER_HEARTBEAT].raw == 50  # the service's valve_heartbeat_ms
    written = dev.link.written
    assert written[:2] == ((co.PRODUCER_HEARTBEAT, 0, 500), (co.SPOOL_MONITORING_DELAY_MS, 0, 99))
    assert (co.PRODUCER_HEARTBEAT, 0, 50) in written[2:]


def test_no_valve_at_the_node_id_is_a_boot_error(plant: PlantConfig) -> None:
    v = _valve(plant)
    net = LinkedNetwork(lambda cid, data: v.handle(v.t_s, cid, data))
    with pytest.raises(BootError, match="no boot-up message"):
        boot_valve(net, DeviceConfig(profile="cia408", node_id=NID + 1, boot_timeout_s=0.05))


def _cycle(v: CiA408Valve, dev: CiA408Device, k: int, setpoint: float) -> tuple[object, int]:
    """One cycle: SYNC from the device port, the valve's TPDOs back, the command out."""
    t = k * 1e-3
    sample = None
    for f in dev.tick(t):
        for tid, data in v.handle(t, *f):
            got = dev.receive(ReceivedFrame(t, tid, data))
            if got is not None and got.sample is not None:
                sample = got.sample
    cid, data = dev.command(setpoint)
    v.handle(t, cid, data)
    v.end_period()
    return sample, int.from_bytes(data[:2], "little")


def test_the_control_word_walks_disabled_hold_active_one_checked_step_per_cycle(
        plant: PlantConfig) -> None:
    v = _valve(plant)
    dev, _ = _boot(v)
    states, words = [], []
    for k in range(5):
        sample, cw = _cycle(v, dev, k, 0.1)
        states.append(dev.state)
        words.append(co.requested(cw))
    S, R = co.DeviceState, co.Request
    assert states == [S.DISABLED, S.HOLD, S.ACTIVE, S.ACTIVE, S.ACTIVE]
    assert words == [R.HOLD, R.ACTIVE, R.ACTIVE, R.ACTIVE, R.ACTIVE]
    assert sample is not None and sample.node_active and sample.periods == 1  # type: ignore[attr-defined]


def test_a_faulted_valve_gets_hold_until_the_operator_resets(plant: PlantConfig) -> None:
    v = _valve(plant)
    dev, _ = _boot(v)
    for k in range(3):
        _cycle(v, dev, k, 0.1)
    v.faults.device_fault = True
    for k in range(3, 6):
        _, cw = _cycle(v, dev, k, 0.1)
    assert dev.state is co.DeviceState.FAULT_HOLD and co.requested(cw) is co.Request.HOLD
    assert [e.code for e in dev.emergencies] == [co.EMCY_DEVICE_HARDWARE]
    v.faults.device_fault = False
    for k in range(6, 9):  # the cause is gone, but nobody asked for a reset
        _, cw = _cycle(v, dev, k, 0.1)
    assert dev.state is co.DeviceState.FAULT_HOLD and not cw & co.BIT_R
    dev.request_fault_reset()
    seen = []
    for k in range(9, 14):
        _, cw = _cycle(v, dev, k, 0.1)
        seen.append((dev.state, bool(cw & co.BIT_R)))
    assert seen[0] == (co.DeviceState.FAULT_HOLD, True)
    assert seen[-1] == (co.DeviceState.ACTIVE, False)
    assert dev.emergencies[-1].code == co.EMCY_NO_ERROR


def test_missing_and_stale_tpdos_are_no_sample(plant: PlantConfig) -> None:
    v = _valve(plant)
    dev, _ = _boot(v)
    for k in range(3):
        _cycle(v, dev, k, 0.0)
    v.faults.tpdo_drop = True
    assert _cycle(v, dev, 3, 0.0)[0] is None
    v.faults.tpdo_drop = False
    sample, _ = _cycle(v, dev, 4, 0.0)
    assert sample is not None and sample.periods == 2  # type: ignore[attr-defined]
    v.faults.tpdo_stale = True
    got = [_cycle(v, dev, k, 0.0)[0] for k in range(5, 9)]
    assert got[0] is not None and got[1] is not None  # a repeat is possible once
    assert got[2] is None and got[3] is None
    assert dev.counts.stale == 2 and dev.counts.missed_cycles == 1


def test_the_sample_after_a_missed_cycle_has_an_uncertain_time(plant: PlantConfig) -> None:
    """PDOs carry no counter: the answer to a SYNC that arrives after the next SYNC reads
    as the next cycle's (a cycle older than its time). So the first sample after a missed
    cycle is flagged, and the node treats it as a late sample (its reconstructions restart,
    no new alarm for fdi.decision.late_quiet_s); a second pair within one cycle is counted late."""
    v = _valve(plant)
    dev, _ = _boot(v)
    for k in range(3):
        _cycle(v, dev, k, 0.0)

    def answers(t: float) -> list[tuple[int, bytes]]:
        return [f for sync in dev.tick(t) for f in v.handle(t, *sync)]

    held = answers(3e-3)  # the valve answered SYNC 3 late: after SYNC 4 went out
    v.end_period()
    fresh = answers(4e-3)
    v.end_period()
    got = [dev.receive(ReceivedFrame(4e-3, cid, data)) for cid, data in held + fresh]
    samples = [g for g in got if g is not None and g.sample is not None]
    assert len(samples) == 1 and samples[0].frames_lost and samples[0].timing_uncertain
    assert dev.counts.missed_cycles == 1 and dev.counts.late >= 1
    sample, _ = _cycle(v, dev, 5, 0.0)
    assert sample is not None
    fine = [dev.receive(ReceivedFrame(6e-3, cid, data)) for cid, data in answers(6e-3)]
    assert any(g is not None and g.sample is not None and not g.timing_uncertain
               for g in fine)
