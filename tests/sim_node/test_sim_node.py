"""Sim node protocol and runtime on python-can's virtual bus (in-process, real frames)."""

import threading
import uuid
from collections.abc import Iterator

import can
import pytest
from support import node_running

from dbc.codec import Codec
from dbc.e2e import CounterTx
from dbc.messages import (
    ControlWord,
    FaultKind,
    FaultReaction,
    NodeState,
    NodeStatus,
    SensorData,
    ValveCommand,
)
from ehfdi.cli.main import main as ehfdi
from sim_node import params
from sim_node.config import NodeConfig, TimingConfig
from sim_node.node import SimNode
from sim_node.params import PlantConfig
from sim_node.runtime import NodeRuntime
from sim_node.simulator import Simulator

CODEC = Codec()


def _channel() -> str:
    return f"test-{uuid.uuid4().hex[:8]}"


@pytest.fixture
def node(plant: PlantConfig) -> SimNode:
    return SimNode(Simulator(plant, 1), NodeConfig(), CODEC, lockstep=True)


def _cmd(
    tx: CounterTx, sensor_counter: int, u: float, word: ControlWord = ControlWord.ACTIVE
) -> tuple[int, bytes]:
    return CODEC.encode(ValveCommand(tx.next(), sensor_counter, word, u))


def test_command_is_held_and_applied_next_period(node: SimNode) -> None:
    tx = CounterTx()
    frames = node.begin_period()
    sensor = CODEC.decode(*frames[0])
    assert isinstance(sensor, SensorData) and sensor.node_state is NodeState.DISABLED
    assert node.end_period() == 0.0  # nothing received yet: spool centred
    node.begin_period()
    node.handle(*_cmd(tx, sensor.counter, 0.25))
    assert node.state is NodeState.ACTIVE
    assert node.end_period() == 0.25
    node.begin_period()
    assert node.end_period() == 0.25  # zero-order hold


def test_watchdog_centres_spool_and_resumes(node: SimNode) -> None:
    tx = CounterTx()
    for _ in range(5):
        node.begin_period()
        node.handle(*_cmd(tx, node.last_sensor_counter, 0.5))
        node.end_period()
    applied = []
    for _ in range(15):  # the service goes quiet
        node.begin_period()
        applied.append(node.end_period())
    # valid command at t_k acts until t_k + watchdog (10 ms), then the spool is centred
    assert applied[:10] == [0.5] * 10 and applied[10:] == [0.0] * 5
    assert node.state is NodeState.FAULT_HOLD
    assert node.fault_reaction is FaultReaction.COMMAND_TIMEOUT_CENTRE
    status = CODEC.decode(*node.status_frame())
    assert isinstance(status, NodeStatus)
    assert status.fault_reaction is FaultReaction.COMMAND_TIMEOUT_CENTRE
    node.begin_period()
    node.handle(*_cmd(tx, node.last_sensor_counter, -0.25))
    assert node.end_period() == -0.25
    assert node.state is NodeState.ACTIVE and node.fault_reaction is FaultReaction.NONE
    assert node.watchdog_trips == 1


def test_hold_and_disable_centre_the_spool(node: SimNode) -> None:
    tx = CounterTx()
    node.begin_period()
    node.handle(*_cmd(tx, 0, 0.5, ControlWord.HOLD))
    assert node.state is NodeState.HOLD and node.end_period() == 0.0
    node.begin_period()
    node.handle(*_cmd(tx, 0, 0.5, ControlWord.DISABLE))
    assert node.state is NodeState.DISABLED and node.end_period() == 0.0


def test_bad_frames_are_counted_not_applied(node: SimNode) -> None:
    tx = CounterTx()
    node.begin_period()
    fid, data = _cmd(tx, 0, 0.5)
    node.handle(fid, bytes([data[0] ^ 0xFF]) + data[1:])  # CRC
    node.handle(fid, data[:3])  # length
    node.handle(0x123, b"\x00" * 8)  # unknown id
    node.handle(fid, data)
    node.handle(fid, data)  # repeated counter
    node.handle(CODEC.frame_id("SERVICE_STATUS"), b"\x00" * 8)  # not for the node: ignored
    c = node.receiver.counts
    assert (c.crc, c.length, c.other, c.counter) == (1, 1, 1, 1)
    assert node.commands_ok == 1
    status = CODEC.decode(*node.status_frame())
    assert isinstance(status, NodeStatus) and status.rejected == c


@pytest.fixture
def running_node(plant: PlantConfig) -> Iterator[tuple[str, SimNode, NodeRuntime]]:
    """A lockstep node running in a thread on a fresh virtual channel, nobody answering."""
    node = SimNode(Simulator(plant, 1), NodeConfig(), CODEC, lockstep=True)
    with node_running(node) as (channel, rt):
        yield channel, node, rt


def test_ehfdi_inject_changes_leakage_and_is_acknowledged(running_node, capsys) -> None:
    channel, node, _ = running_node
    assert ehfdi(["inject", "L1", "--timeout", "10", "-i", "virtual", "-c", channel]) == 0
    assert "accepted" in capsys.readouterr().out
    assert FaultKind.INTERNAL_LEAKAGE in node.sim.faults.active
    assert node.sim.params[params.I_CTM] == pytest.approx(5e-12)
    assert ehfdi(["inject", "S1", "--magnitude", "1e5", "-i", "virtual", "-c", channel]) == 0
    assert node.sim.faults.active[FaultKind.P1_BIAS].spec.magnitude == 1e5
    assert ehfdi(["inject", "L1", "--clear", "-i", "virtual", "-c", channel]) == 0
    assert FaultKind.INTERNAL_LEAKAGE not in node.sim.faults.active
    assert ehfdi(["inject", "--clear", "-i", "virtual", "-c", channel]) == 0
    assert not node.sim.faults.active


def test_inject_without_node_fails_and_bad_input_exits_2(capsys) -> None:
    assert ehfdi(["inject", "L1", "--timeout", "0.2", "-i", "virtual", "-c", _channel()]) == 1
    assert ehfdi(["inject", "NOPE", "-i", "virtual", "-c", _channel()]) == 2
    assert ehfdi(["inject", "L1", "--magnitude", "-1", "-i", "virtual", "-c", _channel()]) == 2
    err = capsys.readouterr().err
    assert "unknown fault 'NOPE'" in err and "--magnitude" in err


def test_injection_disabled_is_refused(plant: PlantConfig) -> None:
    node = SimNode(Simulator(plant, 1), NodeConfig(injection_enabled=False), CODEC, lockstep=True)
    from dbc.messages import FaultInject, FaultInjectAck, InjectAction, InjectResult

    (reply,) = node.handle(*CODEC.encode(
        FaultInject(FaultKind.INTERNAL_LEAKAGE, InjectAction.INJECT, 0.0, 5e-12, 9, 0)))
    ack = CODEC.decode(*reply)
    assert isinstance(ack, FaultInjectAck) and ack.result is InjectResult.INJECTION_DISABLED
    assert not node.sim.faults.active


def test_lockstep_waits_for_the_answer(plant: PlantConfig) -> None:
    """With an answering peer every period is answered: no timeouts, commands applied."""
    channel = _channel()
    sim = Simulator(plant, 1)
    node = SimNode(sim, NodeConfig(), CODEC, lockstep=True)
    with can.Bus(interface="virtual", channel=channel) as nb, \
            can.Bus(interface="virtual", channel=channel) as pb:
        rt = NodeRuntime(nb, node, TimingConfig("lockstep", 1.0))
        stop = threading.Event()
        th = threading.Thread(target=rt.run, args=(stop, 300), daemon=True)
        th.start()
        tx = CounterTx()
        answered = 0
        while th.is_alive() or answered < 300:
            msg = pb.recv(timeout=0.5)
            if msg is None:
                break
            decoded = CODEC.decode(msg.arbitration_id, bytes(msg.data))
            if isinstance(decoded, SensorData):
                fid, data = _cmd(tx, decoded.counter, 0.1)
                pb.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
                answered += 1
        th.join(5)
    assert rt.stats.periods == 300 and rt.stats.lockstep_timeouts == 0
    assert node.commands_ok >= 299 and sim.last_command == pytest.approx(0.1, abs=1e-4)
    assert node.watchdog_trips == 0


def test_lockstep_times_out_without_peer(running_node) -> None:
    _, _, rt = running_node
    import time

    time.sleep(0.2)
    assert rt.stats.lockstep_timeouts >= 5
    assert rt.stats.periods - rt.stats.lockstep_timeouts in (0, 1)


def test_realtime_mode_keeps_pace(plant: PlantConfig) -> None:
    node = SimNode(Simulator(plant, 1), NodeConfig(), CODEC, lockstep=False)
    import time

    with can.Bus(interface="virtual", channel=_channel()) as bus:
        rt = NodeRuntime(bus, node, TimingConfig("realtime"))
        t0 = time.monotonic()
        rt.run(threading.Event(), max_periods=200)
        wall = time.monotonic() - t0
    assert rt.stats.periods == 200
    assert wall >= 0.199  # never faster than real time
    assert node.sim.t_s == pytest.approx(0.2)


@pytest.mark.slow
def test_sim_node_cli_runs_and_sends_final_status(capsys) -> None:
    channel = _channel()
    with can.Bus(interface="virtual", channel=channel) as listener:
        code = ehfdi(["sim-node", "--lockstep", "--duration", "0.005", "-i", "virtual", "-c", channel])
        assert code == 0
        names = []
        while (msg := listener.recv(timeout=0.0)) is not None:
            names.append(CODEC.message_name(msg.arbitration_id))
    assert names.count("SENSOR_DATA") == 5
    assert names[-1] == "NODE_STATUS" and names[0] == "SENSOR_DATA"
    assert "stopped at t=0.005" in capsys.readouterr().err


def test_late_pump_still_handles_waiting_frames_and_hooks_see_them(plant: PlantConfig) -> None:
    """A real-time period that starts late uses the command already waiting for it."""
    node = SimNode(Simulator(plant, 1), NodeConfig(), CODEC, lockstep=False)
    sent: list[int] = []
    received: list[int] = []
    channel = _channel()
    with can.Bus(interface="virtual", channel=channel) as nb, \
            can.Bus(interface="virtual", channel=channel) as peer:
        rt = NodeRuntime(nb, node, TimingConfig("realtime"),
                         on_sent=lambda m: sent.append(m.arbitration_id),
                         on_received=lambda m: received.append(m.arbitration_id))
        rt.start_period()
        fid, data = _cmd(CounterTx(), node.last_sensor_counter, 0.3)
        peer.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        rt.pump_until(rt.clock() - 1.0)  # deadline long past
    assert node.commands_ok == 1 and node.state is NodeState.ACTIVE
    assert received == [fid]
    assert sent[0] == CODEC.frame_id("SENSOR_DATA")


def test_the_reference_mark_is_reported_in_the_sample_after_the_rod_passes_it(
        plant: PlantConfig) -> None:
    """SENSOR_DATA.ReferenceMark: set in the one sample after the true rod crossed the mark,
    in either direction, whatever the reading says; never on an axis without a mark."""
    from sim_node.node import MarkSwitch
    switch = MarkSwitch(0.01)
    path = [0.0, 0.005, 0.0099, 0.0101, 0.012, 0.012, 0.0095, 0.009]
    assert [switch.passed(x) for x in path] == [False, False, False, True, False, False,
                                                True, False]
    tx = CounterTx()
    for mark_m, expect in ((0.0005, True), (None, False)):
        node = SimNode(Simulator(plant, 1), NodeConfig(reference_mark_m=mark_m), CODEC,
                       lockstep=True)
        marks = []
        for _ in range(300):  # the rod driven outwards through 0.5 mm
            sensor = CODEC.decode(*node.begin_period()[0])
            assert isinstance(sensor, SensorData)
            marks.append(sensor.reference_mark)
            node.handle(*_cmd(tx, sensor.counter, 0.05))
            node.end_period()
        assert node.sim.state.position_m > 0.0005
        assert sum(marks) == (1 if expect else 0)
