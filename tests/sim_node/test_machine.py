"""The sim node as the machine's controller: MACHINE_STATUS (the permission for the service's
active tests) from the DBC node and the CiA 408 valve's runtime, on python-can's virtual
bus, and ``ehfdi sim-node --no-test-permit`` / SIGUSR1."""

import threading
import time
import uuid
from collections.abc import Callable

import can
import pytest

from dbc.codec import Codec
from dbc.messages import MachineStatus, SensorData
from dbc.receiver import Receiver
from ehfdi.cli.main import main as ehfdi
from ehfdi.cli.sim_node_cmd import toggle_test_permit
from service.config import ServiceConfig
from service.dbc_device import DbcDevice
from service.node import ServiceNode
from service.pipeline import Pipeline
from service.runtime import ServiceRuntime
from sim_node.cia408_runtime import ValveRuntime
from sim_node.cia408_valve import CiA408Valve
from sim_node.config import MachineConfig, NodeConfig, TimingConfig, load_sim_node_config
from sim_node.machine import MachineStandIn
from sim_node.node import SimNode
from sim_node.params import PlantConfig
from sim_node.runtime import NodeRuntime
from sim_node.simulator import Simulator

CODEC = Codec()
MACHINE_ID = CODEC.frame_id("MACHINE_STATUS")


def _channel() -> str:
    return f"test-{uuid.uuid4().hex[:8]}"


def _machine_frames(bus: can.BusABC) -> list[MachineStatus]:
    rx = Receiver(CODEC, {"MACHINE_STATUS"})
    out = []
    while (msg := bus.recv(timeout=0.0)) is not None:
        if msg.arbitration_id == MACHINE_ID:
            got = rx.receive(msg.arbitration_id, bytes(msg.data))
            assert isinstance(got, MachineStatus), got  # CRC and counter check pass
            out.append(got)
    return out


def test_the_stand_in_sends_every_period_of_simulated_time() -> None:
    m = MachineStandIn(CODEC, MachineConfig())
    sent = [(round(k * 1e-3, 3), f) for k in range(45) for f in m.frames(k * 1e-3)]
    assert [t for t, _ in sent] == [0.0, 0.01, 0.02, 0.03, 0.04]
    m.permit = False
    (frame,) = m.frames(0.05)
    assert CODEC.decode(*frame) == MachineStatus(5, False)
    assert MachineStandIn(CODEC, MachineConfig(period_s=0.0)).frames(0.0) == []


def test_the_config_grants_the_permission_every_10_ms() -> None:
    cfg, _ = load_sim_node_config()
    assert cfg.machine == MachineConfig(test_permit=True, period_s=0.01)


def test_the_dbc_node_sends_it_beside_its_frames_on_the_bus(plant: PlantConfig) -> None:
    channel = _channel()
    node = SimNode(Simulator(plant, 1), NodeConfig(), CODEC, lockstep=False,
                   machine=MachineConfig(test_permit=False))
    with can.Bus(interface="virtual", channel=channel) as nb, \
            can.Bus(interface="virtual", channel=channel) as listener:
        rt = NodeRuntime(nb, node, TimingConfig("lockstep", 0.001))
        for _ in range(25):
            rt.start_period()
        frames = _machine_frames(listener)
    assert [f.counter for f in frames] == [0, 1, 2] and not any(f.test_permit for f in frames)


def test_the_cia408_valve_runtime_sends_it_in_the_plant_periods(plant: PlantConfig) -> None:
    channel = _channel()
    valve = CiA408Valve(Simulator(plant, 1), 2)
    with can.Bus(interface="virtual", channel=channel) as vb, \
            can.Bus(interface="virtual", channel=channel) as listener:
        vrt = ValveRuntime(vb, valve, lockstep=True, machine=MachineStandIn(CODEC, MachineConfig()))
        for _ in range(35):
            vrt.step_period()
        frames = _machine_frames(listener)
    assert [f.counter for f in frames] == [0, 1, 2, 3] and all(f.test_permit for f in frames)


def _wait(cond: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.002)
    return True


def test_the_service_follows_the_permission_across_the_bus(cfg: ServiceConfig,
                                                           plant: PlantConfig) -> None:
    """Granted, withdrawn by the frame, granted again, then withdrawn by the service's own
    timeout (wall time) when the machine falls silent."""
    channel = _channel()
    node = SimNode(Simulator(plant, 1), NodeConfig(), CODEC, lockstep=True)
    service = ServiceNode(Pipeline(cfg), cfg, CODEC, DbcDevice(CODEC, cfg.runtime))
    stop = threading.Event()
    with can.Bus(interface="virtual", channel=channel) as nb, \
            can.Bus(interface="virtual", channel=channel) as sb:
        srt = ServiceRuntime(sb, service)
        th = threading.Thread(target=srt.run, args=(stop,), daemon=True)
        th.start()
        rt = NodeRuntime(nb, node, TimingConfig("lockstep", 1.0))
        try:
            rt.run(threading.Event(), max_periods=30)
            assert _wait(lambda: service.pipeline.test_permitted)
            node.machine.permit = False
            rt.run(threading.Event(), max_periods=30)
            assert _wait(lambda: not service.pipeline.test_permitted)
            node.machine.permit = True
            rt.run(threading.Event(), max_periods=30)
            assert _wait(lambda: service.pipeline.test_permitted)
            node.machine.period_s = 0.0  # the machine's controller falls silent
            rt.run(threading.Event(), max_periods=30)
            t0 = time.monotonic()
            assert _wait(lambda: not service.pipeline.test_permitted)
            assert time.monotonic() - t0 < 0.5
        finally:
            stop.set()
            th.join(5)
    assert service.rejected.crc == 0 and service.rejected.counter == 0


@pytest.mark.parametrize("flag, permit", [([], True), (["--no-test-permit"], False)])
def test_sim_node_cli_grants_or_withholds_it(flag: list[str], permit: bool,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    channel = _channel()
    with can.Bus(interface="virtual", channel=channel) as listener:
        code = ehfdi(["sim-node", "--lockstep", "--duration", "0.025", *flag, "-i", "virtual",
                      "-c", channel])
        assert code == 0
        frames = _machine_frames(listener)
    assert [f.test_permit for f in frames] == [permit] * 3
    err = capsys.readouterr().err
    assert f"active tests {'permitted' if permit else 'not permitted'}" in err


def test_sigusr1_toggles_the_permission_of_every_axis(plant: PlantConfig,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    nodes = [SimNode(Simulator(plant, k), NodeConfig(), Codec.for_node(k + 1), lockstep=True)
             for k in range(2)]
    toggle_test_permit(nodes)
    assert [n.machine.permit for n in nodes] == [False, False]
    assert "active tests not permitted" in capsys.readouterr().err
    toggle_test_permit(nodes)
    frame_id, data = nodes[1].machine.frames(0.0)[0]
    assert frame_id == 0x211 and nodes[1].codec.decode(frame_id, data) == MachineStatus(0, True)
    assert isinstance(CODEC.decode(*nodes[0].begin_period()[0]), SensorData)
