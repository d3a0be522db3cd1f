"""The live runtime on a CPU too slow for its 1 ms tick (service/runtime.py, ``TICK_SHARE``;
docs/cia408.md, "A CPU too slow for the tick"): two CiA 408 axes on one SYNC, in simulated
time, every tick of an axis and every sample costing the time it would on a CPU some 30
times slower than a desktop's (the emulated VM of the vcan suite), the frames held in a
receive queue that drops what arrives while it is full, as a SocketCAN socket's receive
buffer does.

Simulated time makes the run exact: the bus's clock advances only while the runtime waits
for a frame or spends the work's cost (``CpuCostPort``), and each valve's answers are the
real simulated valve's TPDOs, sent 0.3-0.6 ms after the SYNC."""

import collections
import heapq
import threading
from dataclasses import dataclass

import can

from dbc import cia408 as co
from dbc.codec import Codec
from dbc.frame import ReceivedFrame
from dbc.messages import RejectCounts
from ehfdi.axes import numbered_axes
from ehfdi.profiles import get_profile
from service.cia408_boot import LinkedNetwork, boot_valve
from service.cia408_device import CiA408Device
from service.config import ServiceConfig, at_cycle
from service.dbc_device import DbcDevice
from service.device import DeviceInput, Frame
from service.node import ServiceNode
from service.pipeline import Pipeline
from service.runtime import TICK_SHARE, ServiceRuntime
from sim_node.cia408_valve import CiA408Valve
from sim_node.params import PlantConfig
from sim_node.simulator import Simulator

CYCLE_S = 0.05
CYCLES = 160
TICK_COST_S = 0.0025
"""One axis's tick (its node's supervision, its recorder's tick records and batch sends:
40-80 us on a desktop's CPU)."""
SAMPLE_COST_S = 0.012
"""One axis's sample: the pipeline's step and the recorder's copy of it (0.2-0.5 ms)."""
FRAME_COST_S = 0.00025
"""Any other frame (a TPDO1 waiting for its TPDO2, a SYNC, a heartbeat: 5-10 us)."""
RECEIVE_QUEUE_FRAMES = 250
"""About what a SocketCAN socket's default receive buffer holds."""


@dataclass(slots=True)
class VirtualTime:
    now_s: float = 0.0

    def __call__(self) -> float:
        return self.now_s


class ScriptedBus(can.BusABC):
    """Frames arriving at scripted times of ``clock``; ``recv`` waits by advancing the
    clock; a frame arriving while ``capacity`` frames wait unread is dropped."""

    def __init__(self, clock: VirtualTime, capacity: int) -> None:
        super().__init__(channel="scripted")
        self.clock = clock
        self.capacity = capacity
        self.arrivals: list[tuple[float, int, can.Message]] = []
        self.waiting: collections.deque[can.Message] = collections.deque()
        self.sent: list[tuple[float, int]] = []
        self.dropped = 0
        self._scripted = 0

    def at(self, t_s: float, arbitration_id: int, data: bytes) -> None:
        self._scripted += 1  # (frames scripted for one time arrive in script order)
        heapq.heappush(self.arrivals, (t_s, self._scripted, can.Message(
            arbitration_id=arbitration_id, data=data, is_extended_id=False)))

    def _arrive(self) -> None:
        while self.arrivals and self.arrivals[0][0] <= self.clock.now_s:
            _, _, msg = heapq.heappop(self.arrivals)
            if len(self.waiting) >= self.capacity:
                self.dropped += 1
            else:
                self.waiting.append(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        self._arrive()
        if not self.waiting and timeout:
            nxt = self.arrivals[0][0] if self.arrivals else self.clock.now_s + timeout
            self.clock.now_s = min(self.clock.now_s + timeout, max(self.clock.now_s, nxt))
            self._arrive()
        return self.waiting.popleft() if self.waiting else None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append((self.clock.now_s, msg.arbitration_id))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return None, False


class CpuCostPort:
    """A CiA 408 device port whose work takes ``clock`` time: its tick ``TICK_COST_S``,
    a frame completing a sample ``SAMPLE_COST_S``, any other frame ``FRAME_COST_S``."""

    def __init__(self, device: CiA408Device, clock: VirtualTime) -> None:
        self.device = device
        self.clock = clock

    @property
    def rejected(self) -> RejectCounts:
        return self.device.rejected

    def receive(self, frame: ReceivedFrame) -> DeviceInput | None:
        got = self.device.receive(frame)
        sample = got is not None and got.sample is not None
        self.clock.now_s += SAMPLE_COST_S if sample else FRAME_COST_S
        return got

    def command(self, setpoint: float) -> Frame:
        return self.device.command(setpoint)

    def hold(self) -> Frame:
        return self.device.hold()

    def restart(self) -> None:
        self.device.restart()

    def tick(self, t_wall_s: float) -> list[Frame]:
        self.clock.now_s += TICK_COST_S
        return self.device.tick(t_wall_s)

    def frame_ids(self) -> frozenset[int]:
        return self.device.frame_ids()

    def shared_ids(self) -> frozenset[int]:
        return self.device.shared_ids()

    def peer_in_real_time(self) -> bool:
        return self.device.peer_in_real_time()


def _valves_and_devices(cfgs: list[ServiceConfig], plant: PlantConfig
                        ) -> tuple[list[CiA408Valve], list[CiA408Device]]:
    """Each valve booted by the service's real boot sequence (over a direct link)."""
    profile = get_profile("cia408")
    valves, devices = [], []
    for k, c in enumerate(cfgs):
        valve = CiA408Valve(Simulator(plant, 1 + k), c.device.node_id)
        valve.boot()
        net = LinkedNetwork(lambda cid, data, v=valve: v.handle(v.sim.t_s, cid, data))
        link = boot_valve(net, c.device)
        valves.append(valve)
        devices.append(CiA408Device.from_config(
            link, c, sync_produced_here=False, heartbeat_produced_here=k == 0,
            codec=profile.codec(c, one_of_several=True)))
    return valves, devices


def _script(bus: ScriptedBus, valves: list[CiA408Valve], start_s: float) -> list[float]:
    """The SYNCs (counter 1..16) and each valve's answers, its heartbeat every 25 ms
    (with the machine's frames, what else each valve's node id puts on the bus); the
    SYNCs' times."""
    syncs = []
    for n in range(CYCLES):
        t_s = start_s + n * CYCLE_S
        counter = bytes([n % 16 + 1])
        syncs.append(t_s)
        bus.at(t_s, co.SYNC_COB_ID, counter)
        for j, valve in enumerate(valves):
            for i, (fid, data) in enumerate(valve.handle(valve.sim.t_s, co.SYNC_COB_ID,
                                                         counter)):
                bus.at(t_s + 3e-4 + 1e-4 * (3 * j + i), fid, data)
            for _ in range(round(CYCLE_S / valve.sim.period_s)):
                valve.end_period()
            for q in (0, 1):
                bus.at(t_s + 2e-3 + 0.025 * q + 1e-3 * j,
                       co.HEARTBEAT_BASE + valve.node_id, bytes([co.HB_OPERATIONAL]))
    return syncs


def test_both_valves_are_answered_in_their_cycle_when_a_tick_outlasts_its_interval(
        cfg: ServiceConfig, plant: PlantConfig) -> None:
    """A tick of both axes (5 ms) longer than the 1 ms tick interval: the ticks take at
    most ``TICK_SHARE`` of the loop, so both valves' samples are each answered within
    their own cycle, nothing is dropped from the receive queue and no cycle is missed.
    (With a tick due every interval whatever it cost, the loop ticked back to back and
    handled one frame between two ticks: the queue overflowed, valve 2 lost some 40 %
    of its cycles and most of its answers came cycles late.)"""
    cfgs = numbered_axes(at_cycle(cfg, CYCLE_S), 2)
    clock = VirtualTime()
    valves, devices = _valves_and_devices(cfgs, plant)
    nodes = [ServiceNode(Pipeline(c), c, get_profile("cia408").codec(c, one_of_several=True),
                         CpuCostPort(d, clock)) for c, d in zip(cfgs, devices, strict=True)]
    bus = ScriptedBus(clock, RECEIVE_QUEUE_FRAMES)
    rt = ServiceRuntime(bus, nodes[0], clock, axes=[(nodes[1], None)])
    syncs = _script(bus, valves, 0.01)
    rt.run(threading.Event(), duration_s=syncs[-1] + CYCLE_S)
    bus.shutdown()
    assert bus.dropped == 0
    for node, device in zip(nodes, devices, strict=True):
        rpdo = co.RPDO1_BASE + device.link.node_id
        sent = [t for t, fid in bus.sent if fid == rpdo]
        answered = sum(1 for t_s in syncs if any(t_s <= t < t_s + CYCLE_S for t in sent))
        assert device.counts.missed_cycles == 0 and device.counts.late == 0
        assert node.samples >= CYCLES - 1 and answered >= CYCLES - 1, (
            device.link.node_id, node.samples, answered)
    # the ticks went on, at the spacing their cost allows (not one per millisecond)
    run_s = clock.now_s
    tick_s = rt.stats.ticks * 2 * TICK_COST_S
    assert rt.stats.ticks > run_s / 0.1 and tick_s <= 1.2 * TICK_SHARE * run_s, (
        rt.stats.ticks, run_s)


def test_on_a_fast_cpu_the_tick_interval_is_kept(cfg: ServiceConfig) -> None:
    """A tick of a few microseconds: one tick every 1 ms of a silent bus, none stretched."""
    clock = VirtualTime()
    codec = Codec()
    node = ServiceNode(Pipeline(cfg), cfg, codec, DbcDevice(codec, cfg.runtime))
    bus = ScriptedBus(clock, RECEIVE_QUEUE_FRAMES)
    rt = ServiceRuntime(bus, node, clock)
    rt.run(threading.Event(), duration_s=0.1)
    bus.shutdown()
    assert 99 <= rt.stats.ticks <= 101 and rt.stats.stretched_ticks == 0
