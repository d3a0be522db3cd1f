"""The simulated CiA 408 valve: NMT, SDO (canopen's client against it), the device state
machine, the synchronous PDOs and their one cycle of latency, EMCY and fault reset."""

import threading

import canopen
import pytest

from dbc import cia408 as co
from service.cia408_boot import LinkedNetwork
from sim_node.cia408_valve import CiA408Valve
from sim_node.params import PlantConfig
from sim_node.simulator import Simulator

NID = 3


@pytest.fixture
def valve(plant: PlantConfig) -> CiA408Valve:
    v = CiA408Valve(Simulator(plant, 1), NID)
    v.boot()
    return v


def _sdo(valve: CiA408Valve) -> canopen.RemoteNode:
    net = LinkedNetwork(lambda cid, data: valve.handle(valve.t_s, cid, data))
    node = canopen.RemoteNode(NID, co.load_dictionary(NID))
    net.add_node(node)
    return node


def _rpdo(cw: int, spool: float) -> tuple[int, bytes]:
    return co.RPDO1_BASE + NID, co.pdo_layout(co.load_dictionary(NID), co.RPDO1_MAP).pack(
        cw, co.spool_raw(spool))


def _operational(valve: CiA408Valve) -> None:
    valve.handle(0.0, co.NMT_COB_ID, bytes([co.NMT_START, NID]))
    assert valve.nmt_state == "OPERATIONAL"


def _cycle(valve: CiA408Valve, t_s: float) -> list[tuple[int, bytes]]:
    return valve.handle(t_s, co.SYNC_COB_ID, b"")


def _status(frames: list[tuple[int, bytes]]) -> co.DeviceState | None:
    tp1 = [d for i, d in frames if i == co.TPDO1_BASE + NID]
    return co.state_of(int.from_bytes(tp1[0][:2], "little")) if tp1 else None


def test_boot_up_then_heartbeat_from_its_producer_time(plant: PlantConfig) -> None:
    v = CiA408Valve(Simulator(plant, 1), NID)
    assert v.boot() == [(co.HEARTBEAT_BASE + NID, b"\x00")]
    assert v.nmt_state == "PRE-OPERATIONAL"
    assert v.tick(0.0) == []  # 0x1017 = 0 in the EDS: no heartbeat
    _sdo(v).sdo[co.PRODUCER_HEARTBEAT].raw = 20
    sent = [t for t in (0.0, 0.01, 0.02, 0.03, 0.04) if v.tick(t)]
    assert sent == [0.0, 0.02, 0.04]
    assert v.tick(0.06) == [(co.HEARTBEAT_BASE + NID, bytes([co.HB_PRE_OPERATIONAL]))]


def test_sdo_serves_the_dictionary_through_canopens_client(valve: CiA408Valve) -> None:
    node = _sdo(valve)
    assert node.sdo[co.DEVICE_TYPE].raw == 0x198
    assert node.sdo[co.SPOOL_REFERENCE].raw == 16384
    node.sdo[co.SPOOL_MONITORING_DELAY_MS].raw = 50
    assert node.sdo[co.SPOOL_MONITORING_DELAY_MS].raw == 50
    with pytest.raises(canopen.SdoAbortedError):
        node.sdo[co.DEVICE_TYPE].raw = 1  # read-only


def test_no_pdo_outside_operational(valve: CiA408Valve) -> None:
    assert _cycle(valve, 0.0) == []  # PRE-OPERATIONAL
    _operational(valve)
    assert _status(_cycle(valve, 0.001)) is co.DeviceState.DISABLED
    valve.handle(0.002, co.NMT_COB_ID, bytes([co.NMT_STOP, 0]))  # broadcast stop
    assert valve.nmt_state == "STOPPED" and _cycle(valve, 0.003) == []


def test_the_setpoint_acts_only_in_active_one_cycle_after_its_rpdo(valve: CiA408Valve) -> None:
    _operational(valve)
    _cycle(valve, 0.0)
    hold, active = co.control_word(co.Request.HOLD), co.control_word(co.Request.ACTIVE)
    valve.handle(0.0, *_rpdo(hold, 0.4))
    assert valve.spool_demand() == 0.0  # not before the next SYNC
    assert _status(_cycle(valve, 0.001)) is co.DeviceState.HOLD
    assert valve.spool_demand() == 0.0  # HOLD: the hold setpoint, not the bus's 0.4
    valve.handle(0.001, *_rpdo(active, 0.4))
    assert valve.spool_demand() == 0.0
    assert _status(_cycle(valve, 0.002)) is co.DeviceState.ACTIVE
    assert valve.spool_demand() == pytest.approx(0.4, abs=1e-4)
    # device mode local (not bus): the bus setpoint no longer acts
    _sdo(valve).sdo[co.DEVICE_MODE].raw = 2
    assert valve.spool_demand() == 0.0


def test_the_enable_input_keeps_the_valve_disabled(plant: PlantConfig) -> None:
    enabled = [False]
    v = CiA408Valve(Simulator(plant, 1), NID, enable_input=lambda: enabled[0])
    v.boot()
    _operational(v)
    _cycle(v, 0.0)
    v.handle(0.0, *_rpdo(co.control_word(co.Request.ACTIVE), 0.2))
    assert _status(_cycle(v, 0.001)) is co.DeviceState.DISABLED
    enabled[0] = True
    assert _status(_cycle(v, 0.002)) is co.DeviceState.ACTIVE


def _emcy(frames: list[tuple[int, bytes]]) -> list[int]:
    return [int.from_bytes(d[:2], "little") for i, d in frames if i == co.EMCY_BASE + NID]


def test_a_device_fault_emcy_fault_hold_and_reset_on_the_rising_edge_only(
        valve: CiA408Valve) -> None:
    _operational(valve)
    active = co.control_word(co.Request.ACTIVE)
    valve.handle(0.0, *_rpdo(active, 0.3))
    _cycle(valve, 0.0)
    valve.faults.device_fault = True
    frames = _cycle(valve, 0.001)
    assert _emcy(frames) == [co.EMCY_DEVICE_HARDWARE]
    assert _status(frames) is co.DeviceState.FAULT_REACTION
    assert _status(_cycle(valve, 0.002)) is co.DeviceState.FAULT_HOLD
    assert valve.spool_demand() == 0.0  # the hold setpoint
    reset = co.control_word(co.Request.DISABLED, reset=True)
    valve.handle(0.002, *_rpdo(reset, 0.0))
    assert _status(_cycle(valve, 0.003)) is co.DeviceState.FAULT_DISABLED  # cause still there
    valve.faults.device_fault = False
    valve.handle(0.003, *_rpdo(reset, 0.0))  # R held high: no new edge
    assert _status(_cycle(valve, 0.004)) is co.DeviceState.FAULT_DISABLED
    valve.handle(0.004, *_rpdo(co.control_word(co.Request.DISABLED), 0.0))
    _cycle(valve, 0.005)
    valve.handle(0.005, *_rpdo(reset, 0.0))
    frames = _cycle(valve, 0.006)
    assert _status(frames) is co.DeviceState.DISABLED
    assert _emcy(frames) == [co.EMCY_NO_ERROR]


def test_a_jammed_spool_trips_the_control_deviation_monitor_after_its_delay(
        valve: CiA408Valve) -> None:
    _operational(valve)
    valve.handle(0.0, *_rpdo(co.control_word(co.Request.ACTIVE), 0.5))
    valve.faults.spool_jammed = 0.0
    trips = []
    for k in range(40):
        frames = _cycle(valve, k * 1e-3)
        if _emcy(frames):
            trips.append((k, _emcy(frames)))
        valve.end_period()
    # deviation 0.5 x 16384 > 512 from the first period in ACTIVE on; delay 30 ms: the
    # monitor (after each plant period) raises the fault 30 ms later, the next SYNC's
    # frames carry its EMCY
    assert trips == [(31, [co.EMCY_SPOOL_CONTROL_DEVIATION])]
    # now FAULT_HOLD: the demand is the hold setpoint (0), where the spool sticks
    assert valve.state is co.DeviceState.FAULT_HOLD
    assert int(_sdo(valve).sdo[co.SPOOL_DEVIATION].raw) == 0


def test_stale_and_dropped_tpdos(valve: CiA408Valve) -> None:
    _operational(valve)
    first = _cycle(valve, 0.0)
    valve.end_period()
    valve.faults.tpdo_stale = True
    stale = [_cycle(valve, k * 1e-3) for k in (1, 2)]
    valve.end_period()
    assert stale[0] == stale[1]
    valve.faults.tpdo_stale, valve.faults.tpdo_drop = False, True
    assert [i for i, _ in _cycle(valve, 0.003)] == []
    assert [i for i, _ in first] == [co.TPDO1_BASE + NID, co.TPDO2_BASE + NID,
                                     co.TPDO3_BASE + NID]


def test_nmt_reset_reboots_with_the_dictionarys_defaults(valve: CiA408Valve) -> None:
    node = _sdo(valve)
    node.sdo[co.SPOOL_MONITORING_DELAY_MS].raw = 99
    frames = valve.handle(0.0, co.NMT_COB_ID, bytes([co.NMT_RESET_NODE, NID]))
    assert (co.HEARTBEAT_BASE + NID, b"\x00") in frames
    assert node.sdo[co.SPOOL_MONITORING_DELAY_MS].raw == 30
    assert valve.nmt_state == "PRE-OPERATIONAL" and valve.state is co.DeviceState.DISABLED


def test_the_masters_heartbeat_lost_is_a_fault_of_the_valve(valve: CiA408Valve) -> None:
    node = _sdo(valve)
    node.sdo[co.CONSUMER_HEARTBEAT][1].raw = (0x7F << 16) | 200  # master 127, 200 ms
    _operational(valve)
    valve.handle(0.0, *_rpdo(co.control_word(co.Request.ACTIVE), 0.0))  # (spool at rest)
    master = (co.HEARTBEAT_BASE + 0x7F, bytes([co.HB_OPERATIONAL]))
    trips = []
    for k in range(400):
        t = k * 1e-3
        if k < 100 and k % 50 == 0:  # the master's heartbeat, then silence from 0.05 s on
            valve.handle(t, *master)
        frames = valve.tick(t) + _cycle(valve, t)
        trips += [(k, c) for c in _emcy(frames)]
    assert trips == [(251, co.EMCY_HEARTBEAT_CONSUMER)]  # 0.05 s + 0.2 s, then the check
    assert valve.state is co.DeviceState.FAULT_HOLD


def test_a_stopped_valve_sends_no_emcy_when_the_masters_heartbeat_ends(
        valve: CiA408Valve) -> None:
    """NMT STOPPED: no EMCY (CiA 301: only NMT and the heartbeat run in that state), though
    the lost heartbeat is still a fault of the valve, whose EMCY goes out once the valve
    leaves STOPPED. (Found on vcan0: a service stopping
    its two valves, then its heartbeat, had valve 1 send 0x8130 in STOPPED.)"""
    node = _sdo(valve)
    node.sdo[co.CONSUMER_HEARTBEAT][1].raw = (0x7F << 16) | 200  # master 127, 200 ms
    _operational(valve)
    valve.handle(0.0, co.HEARTBEAT_BASE + 0x7F, bytes([co.HB_OPERATIONAL]))
    valve.handle(0.01, co.NMT_COB_ID, bytes([co.NMT_STOP, NID]))
    assert valve.nmt_state == "STOPPED"
    frames = [f for k in range(400) for f in valve.tick(k * 1e-3)]
    assert _emcy(frames) == [] and valve.stats.emcys == 0
    assert valve.state is co.DeviceState.FAULT_REACTION
    valve.handle(0.4, co.NMT_COB_ID, bytes([co.NMT_START, NID]))  # out of STOPPED: now due
    frames = valve.tick(0.401) + valve.tick(0.402)
    assert _emcy(frames) == [co.EMCY_HEARTBEAT_CONSUMER] and valve.stats.emcys == 1


def test_fault_inject_reaches_the_plant_through_the_dbc_nodes_handler(plant: PlantConfig) -> None:
    from dbc.codec import Codec
    from dbc.messages import FaultInject, FaultInjectAck, FaultKind, InjectAction, InjectResult
    from sim_node.config import NodeConfig
    from sim_node.node import SimNode

    sim = Simulator(plant, 1)
    codec = Codec()
    v = CiA408Valve(sim, NID, injector=SimNode(sim, NodeConfig(), codec, lockstep=True))
    v.boot()
    frame = codec.encode(FaultInject(FaultKind.INTERNAL_LEAKAGE, InjectAction.INJECT, 0.0,
                                     5e-12, 1, 0))
    replies = v.handle(0.0, *frame)
    assert len(replies) == 1
    ack = codec.decode(*replies[0])
    assert isinstance(ack, FaultInjectAck) and ack.result is InjectResult.ACCEPTED
    assert sim.faults.active


def test_the_deviation_monitor_runs_between_syncs_not_only_on_them(valve: CiA408Valve) -> None:
    """A 5 ms SYNC cycle whose setpoint steps by more than the band every cycle: the spool
    follows each step within the cycle, so the deviation is outside the band only for the
    first period after each SYNC. A monitor sampled only at SYNC would see nothing but those
    moments and trip; the valve's electronics monitor continuously, so it must not."""
    _operational(valve)
    step = 2.0 * 512 / 16384  # twice the band of the dictionary's defaults
    for k in range(200):
        if k % 5 == 0:
            u = (k // 5) * step % 0.8
            valve.handle(k * 1e-3, *_rpdo(co.control_word(co.Request.ACTIVE), u))
            frames = _cycle(valve, k * 1e-3)
            assert _emcy(frames) == []
        valve.end_period()
    assert valve.state is co.DeviceState.ACTIVE
    assert valve.stats.emcys == 0


def test_lockstep_syncs_queued_together_are_one_cycle_each_and_only_the_last_answered(
        valve: CiA408Valve) -> None:
    """This process descheduled, three SYNCs wait together: the plant integrates three
    cycles (it stays on the master's SYNC count), and only the last SYNC is answered with
    TPDOs: answers to the two already superseded would reach the master after its newer
    SYNC and read as the answer to it (a stale position with the newest time)."""
    import can

    from sim_node.cia408_runtime import ValveRuntime

    _operational(valve)
    with can.Bus(interface="virtual", channel="cia408-lockstep-queue") as valve_bus, \
            can.Bus(interface="virtual", channel="cia408-lockstep-queue") as master:
        # a wide synchronous window: only the SYNCs waiting behind one another count here
        valve.node.sdo[co.SYNC_WINDOW].raw = 50_000
        rt = ValveRuntime(valve_bus, valve, lockstep=True, cycle_periods=2,
                          lockstep_timeout_s=0.2, answer_in_time=True)
        for _ in range(3):
            master.send(can.Message(arbitration_id=co.SYNC_COB_ID, data=b"",
                                    is_extended_id=False))
        stop = threading.Event()
        rt.serve(stop, max_periods=6)
        assert rt.stats.periods == 6 and valve.stats.syncs == 3
        assert rt.stats.idle_timeouts == 0  # each cycle had its SYNC: none ran on a timeout
        assert rt.stats.late_answers == 2
        answers = []
        while (msg := master.recv(timeout=0.05)) is not None:
            answers.append(msg.arbitration_id)
        tpdo1 = co.TPDO1_BASE + NID
        assert answers.count(tpdo1) == 1 and answers.count(co.TPDO2_BASE + NID) == 1
        tpdos = {co.TPDO1_BASE + NID, co.TPDO2_BASE + NID, co.TPDO3_BASE + NID}
        assert valve.stats.tpdos_sent == len([a for a in answers if a in tpdos])


def test_lockstep_withholds_an_answer_later_than_its_window(valve: CiA408Valve) -> None:
    """A SYNC is answered only within the synchronous window (0x1007, which the master
    writes at boot: half a cycle by default) after its arrival (the bus's receive
    timestamp): later, the master's next SYNC may be out first. The cycle is still
    integrated: the plant stays on the SYNC count."""
    import time

    import can

    from sim_node.cia408_runtime import ValveRuntime

    _operational(valve)
    lag_s = [0.0]
    with can.Bus(interface="virtual", channel="cia408-answer-window") as valve_bus, \
            can.Bus(interface="virtual", channel="cia408-answer-window") as master:
        assert valve.sync_window_s is None  # 0 until the master writes it
        valve.node.sdo[co.SYNC_WINDOW].raw = 50_000  # us, wide: a slow machine's pauses
        assert valve.sync_window_s == pytest.approx(0.05)
        rt = ValveRuntime(valve_bus, valve, lockstep=True, cycle_periods=2,
                          lockstep_timeout_s=0.2, answer_in_time=True,
                          wall_clock=lambda: time.time() + lag_s[0])
        answers = []
        for lag in (0.0, 0.1, 0.0):  # the middle answer would leave 0.1 s after its SYNC
            lag_s[0] = lag
            master.send(can.Message(arbitration_id=co.SYNC_COB_ID, data=b"",
                                    is_extended_id=False))
            rt.serve(threading.Event(), max_periods=2)
            while (msg := master.recv(timeout=0.05)) is not None:
                answers.append(msg.arbitration_id)
        assert rt.stats.periods == 6 and rt.stats.late_answers == 1
        assert answers.count(co.TPDO1_BASE + NID) == 2
