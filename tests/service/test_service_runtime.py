"""The service runtime on python-can's virtual bus and the ``ehfdi service`` command."""

import itertools
import threading
import time

import can
import pytest
from support.service_frames import (
    CODEC,
    decode,
    new_channel,
    sensor_frame,
    service_node,
)

from dbc.codec import Codec
from dbc.e2e import CounterTx
from dbc.frame import ReceivedFrame
from dbc.messages import (
    ControllerKind,
    ControlWord,
    NodeState,
    RejectCounts,
    SensorData,
    ServiceState,
    ServiceStatus,
    ValveCommand,
)
from ehfdi.cli.main import main as ehfdi
from service.config import ServiceConfig, load_service_config
from service.dbc_device import DbcDevice
from service.node import ServiceNode
from service.pipeline import Pipeline
from service.runtime import ServiceRuntime
from sim_node.config import NodeConfig, TimingConfig
from sim_node.node import SimNode
from sim_node.params import PlantConfig
from sim_node.runtime import NodeRuntime
from sim_node.simulator import Simulator

# --- runtime on the virtual bus ------------------------------------------------------


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_runtime_serves_pending_frames_on_a_virtual_bus(cfg: ServiceConfig) -> None:
    channel = new_channel()
    clock = FakeClock()
    node = service_node(cfg)
    with can.Bus(interface="virtual", channel=channel) as sb, \
            can.Bus(interface="virtual", channel=channel) as peer:
        rt = ServiceRuntime(sb, node, clock)
        assert rt.serve_pending() == 0  # tick only: the first heartbeat
        for k in range(3):
            fid, data = sensor_frame(k)
            peer.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        assert rt.serve_pending() == 3
        received = []
        while (msg := peer.recv(timeout=0.1)) is not None:
            received.append(decode((msg.arbitration_id, bytes(msg.data))))
        commands = [m for m in received if isinstance(m, ValveCommand)]
        assert [c.sensor_counter for c in commands] == [0, 1, 2]
        assert isinstance(received[0], ServiceStatus)
        assert rt.stats.frames_received == 3 and rt.stats.send_errors == 0
        clock.t = 0.010  # silence: the poll times out and the tick goes to the safe state
        assert rt.poll(0.001) is False
        assert node.state is ServiceState.SAFE_STATE
        msg = peer.recv(timeout=0.1)
        assert msg is not None
        hold = decode((msg.arbitration_id, bytes(msg.data)))
        assert isinstance(hold, ValveCommand) and hold.control_word is ControlWord.HOLD
        sb.shutdown()
        assert rt.send(sensor_frame(0)) is False  # a closed bus: counted, never raised
        assert rt.stats.send_errors == 1


def test_runtime_closes_the_loop_with_a_lockstep_node(cfg: ServiceConfig,
                                                      plant: PlantConfig) -> None:
    channel = new_channel()
    sim = Simulator(plant, 1)
    sim_node = SimNode(sim, NodeConfig(), CODEC, lockstep=True)
    service = service_node(cfg)
    stop = threading.Event()
    with can.Bus(interface="virtual", channel=channel) as nb, \
            can.Bus(interface="virtual", channel=channel) as sb, \
            can.Bus(interface="virtual", channel=channel) as listener:
        srt = ServiceRuntime(sb, service)
        th = threading.Thread(target=srt.run, args=(stop,), daemon=True)
        th.start()
        rt = NodeRuntime(nb, sim_node, TimingConfig("lockstep", 1.0))
        rt.run(threading.Event(), max_periods=500)
        stop.set()
        th.join(5)
        assert not th.is_alive()
        rt.pump_until(time.monotonic() + 0.05)  # the node handles the final frames
        frames = []
        while (msg := listener.recv(timeout=0.0)) is not None:
            frames.append((msg.arbitration_id, bytes(msg.data)))
    assert rt.stats.lockstep_timeouts == 0 and sim_node.watchdog_trips == 0
    assert sim_node.commands_ok >= 500 and service.samples == 500
    assert service.t_s == pytest.approx(0.499)
    assert sim_node.state is NodeState.HOLD  # the final HOLD command arrived
    statuses = [m for m in map(decode, frames) if isinstance(m, ServiceStatus)]
    assert statuses[-1].state is ServiceState.STOPPING
    assert service.rejected == RejectCounts()


@pytest.mark.slow
def test_ehfdi_service_cli_on_a_virtual_channel(plant: PlantConfig, capsys) -> None:
    channel = new_channel()
    sim_node = SimNode(Simulator(plant, 1), NodeConfig(), CODEC, lockstep=True)
    stop = threading.Event()
    with can.Bus(interface="virtual", channel=channel) as nb, \
            can.Bus(interface="virtual", channel=channel) as listener:
        rt = NodeRuntime(nb, sim_node, TimingConfig("lockstep", 0.002))
        th = threading.Thread(target=rt.run, args=(stop,), daemon=True)
        th.start()
        try:
            code = ehfdi(["service", "--controller", "pid", "--duration", "0.5",
                          "-i", "virtual", "-c", channel])
        finally:
            stop.set()
            th.join(5)
        frames = []
        while (msg := listener.recv(timeout=0.0)) is not None:
            frames.append((msg.arbitration_id, bytes(msg.data)))
    assert code == 0
    assert sim_node.commands_ok > 50
    decoded = list(map(decode, frames))
    statuses = [m for m in decoded if isinstance(m, ServiceStatus)]
    commands = [m for m in decoded if isinstance(m, ValveCommand)]
    assert statuses[0].controller is ControllerKind.PID
    assert statuses[-1].state is ServiceState.STOPPING
    assert commands[-1].control_word is ControlWord.HOLD
    err = capsys.readouterr().err
    assert "service: stopped at" in err and "samples=" in err and "timeouts=" in err


def test_ehfdi_service_bad_config_exits_2(tmp_path, capsys) -> None:
    bad = tmp_path / "service.yaml"
    bad.write_text("controller: arc\nnope: 1\n")
    assert ehfdi(["service", "--config", str(bad), "-i", "virtual", "-c", new_channel()]) == 2
    assert ehfdi(["service", "--duration", "-1", "-i", "virtual", "-c", new_channel()]) == 2
    assert "config error" in capsys.readouterr().err


def test_fault_status_is_sent_periodically_and_on_change() -> None:
    """A P1 bias appears at 2.6 s (after the start's quiet 2 s): FAULT_STATUS says so at
    once, and keeps saying it."""
    from dbc.messages import FaultEstimate, FaultKind, FaultStatus, IsolatedFault
    from sim_node.faults import FaultSpec, ScheduledFault
    from sim_node.params import load_plant

    codec = Codec()
    cfg = load_service_config()
    node = ServiceNode(Pipeline(cfg), cfg, codec, DbcDevice(codec, cfg.runtime))
    sim = Simulator(load_plant(), 1, (ScheduledFault(FaultSpec(FaultKind.P1_BIAS, 2e5), 2.6),))
    tx = CounterTx()
    statuses: list[tuple[float, FaultStatus]] = []
    estimates: list[FaultEstimate] = []
    pending = 0.0
    for k in range(3200):
        r = sim.measure()
        frame = codec.encode(SensorData(tx.next(), NodeState.ACTIVE, r.position_m, r.p1_pa, r.p2_pa))
        for fid, data in node.handle(ReceivedFrame(k * 1e-3, *frame)):
            msg = codec.decode(fid, data)
            if isinstance(msg, ValveCommand):
                pending = msg.spool_setpoint
            elif isinstance(msg, FaultStatus):
                statuses.append((sim.t_s, msg))
            elif isinstance(msg, FaultEstimate):
                estimates.append(msg)
        sim.step(pending)
    assert statuses[0][1].isolated_fault is IsolatedFault.NONE and not statuses[0][1].alarm
    hit = [(t, s) for t, s in statuses if s.isolated_fault is IsolatedFault.P1_SENSOR_BIAS]
    assert hit and 2.6 <= hit[0][0] <= 2.65 and hit[0][1].alarm
    assert hit[0][1].detection_time_s == pytest.approx(2.6, abs=2e-3)
    # periodic: about every 100 ms, before and after the change
    times = [t for t, _ in statuses]
    assert len(times) >= 31 and max(b - a for a, b in itertools.pairwise(times)) <= 0.101
    assert estimates[-1].isolated_fault is IsolatedFault.P1_SENSOR_BIAS
    assert estimates[-1].size_estimate == pytest.approx(2e5, rel=0.1)
