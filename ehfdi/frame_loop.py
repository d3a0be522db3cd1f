"""The sim node and the service as frame-level state machines in one loop, with a channel
between them that can lose, delay, reorder, corrupt or cut frames: bus faults, exactly
repeatable (no python-can, no threads; the clock is the simulator's time).

Per 1 ms period, as over a real bus in real time:

1. the node sends its period's frames (SENSOR_DATA, NODE_STATUS every 50 ms);
2. the channel delivers what is due to the service (at the period's time), which answers
   (VALVE_CMD) and ticks once (timeouts, safe state, status);
3. the channel delivers what is due to the node, which then integrates the period with
   the command in force (its watchdog decides).

A frame delayed by ``d`` periods is delivered ``d`` periods later; delays that overtake
each other reorder frames. Used by the bus-fault tests and ``scripts/fuzz_bus.py``.
"""

import random
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dbc.frame import ReceivedFrame
from ehfdi.scenario import Scenario
from ehfdi.wiring import Axis, build_axis
from service.config import ServiceConfig
from service.device import Frame
from service.driver import ServiceDriver
from service.events import ServiceEvent
from service.node import ServiceNode
from sim_node.node import SimNode

#: a frame on the bus: (id, data) or (id, data, extended, remote, error)
BusFrame = Frame | tuple[int, bytes, bool, bool, bool]
#: decides the fate of one frame: None = lost, else the delay in periods (0 = this period)
Fate = Callable[[int, BusFrame], int | None]


def perfect(_k: int, _frame: BusFrame) -> int | None:
    return 0


@dataclass
class Channel:
    """One direction of the bus: ``fate(period, frame)`` per frame sent."""

    fate: Fate = perfect
    pending: list[tuple[int, int, BusFrame]] = field(default_factory=list)  # (due, seq, frame)
    sent: int = 0
    lost: int = 0
    _seq: int = 0

    def send(self, k: int, frames: "list[BusFrame]") -> None:
        for f in frames:
            self.sent += 1
            d = self.fate(k, f)
            if d is None:
                self.lost += 1
                continue
            self._seq += 1
            self.pending.append((k + d, self._seq, f))

    def due(self, k: int) -> list[BusFrame]:
        """Frames to deliver in period ``k``, in arrival order (due period, then sent)."""
        now = sorted((p for p in self.pending if p[0] <= k), key=lambda p: (p[0], p[1]))
        self.pending = [p for p in self.pending if p[0] > k]
        return [f for _, _, f in now]


@dataclass
class LoopResult:
    t_s: np.ndarray
    error_m: np.ndarray          # true position - reference (the held one after a safe stop)
    command: np.ndarray          # spool command the node applied
    node: SimNode
    service: ServiceNode
    to_service: Channel
    to_node: Channel
    comm_faults: list[str]       # the service's communication state per period
    service_states: list[str]
    events: list[tuple[float, ServiceEvent]] = field(default_factory=list)
    """(service time, event) of every event the service raised."""

    def rms(self, t_from_s: float, t_to_s: float | None = None) -> float:
        return tracking_rms(self.t_s, self.error_m, t_from_s, t_to_s)


def tracking_rms(t_s: np.ndarray, error_m: np.ndarray, t_from_s: float,
                 t_to_s: float | None = None) -> float:
    """RMS of ``error_m`` over the samples with t_from_s <= t <= t_to_s (None: the end)."""
    sel = (t_s >= t_from_s) & (t_s <= (t_to_s if t_to_s is not None else np.inf))
    e = error_m[sel]
    return float(np.sqrt(np.mean(e * e)))


@dataclass
class Periods:
    """What one frame-by-frame run records per plant period: the time, the true tracking
    error (against the held position after a safe stop), the command the node applied,
    the service's communication state and state, and every event the service raised."""

    t_s: np.ndarray
    error_m: np.ndarray
    command: np.ndarray
    comm_faults: list[str] = field(default_factory=list)
    service_states: list[str] = field(default_factory=list)
    events: list[tuple[float, ServiceEvent]] = field(default_factory=list)


    @classmethod
    def of(cls, axis: Axis) -> "Periods":
        n = axis.periods
        return cls(np.empty(n), np.empty(n), np.empty(n))

    def note(self, svc: ServiceNode) -> None:
        """The events of the service's last call, with its time."""
        if svc.events:
            self.events.extend((svc.t_s, e) for e in svc.events)


def run_periods(axis: Axis, svc: ServiceNode, out: Periods,
                period: Callable[[int, float], float],
                before: Callable[[int], None] | None = None) -> None:
    """The frame-by-frame loop of every profile: per plant period k at the simulator's
    time, ``before(k)`` (a test's hook), the truth recorded in ``out``, then
    ``period(k, t)``: the profile's exchange of frames between the simulated node and the
    service's driver (noting the service's events with ``out.note``), ending with the
    period integrated; it returns the command applied."""
    sim = axis.sim
    for k in range(axis.periods):
        t_s = sim.t_s
        out.t_s[k] = t_s
        if before is not None:
            before(k)
        # against what the service follows: held after a safe stop or during a test, the
        # trajectory paused while a test held the axis
        out.error_m[k] = sim.state.position_m - svc.pipeline.reference(t_s).position_m
        out.command[k] = period(k, t_s)
        out.comm_faults.append(svc.comm_fault.name)
        out.service_states.append(svc.state.name)


def _deliver(receive: Callable[..., list[Frame]], frame: BusFrame) -> list[Frame]:
    """The sim node's ``handle`` (the frame's parts)."""
    if len(frame) == 2:
        return receive(frame[0], frame[1])
    arb, data, ext, rtr, err = frame
    return receive(arb, data, is_extended=ext, is_remote=rtr, is_error=err)


def run_frame_loop(scenario: Scenario, *, to_service: Fate = perfect, to_node: Fate = perfect,
                   service: ServiceConfig | None = None,
                   inject: "Callable[[int], list[BusFrame]] | None" = None,
                   service_alive: Callable[[int], bool] | None = None,
                   on_service_frame: Callable[[Frame], None] | None = None,
                   node_key: bytes | None = None) -> LoopResult:
    """Run ``scenario`` with the channels' fates; ``inject(k)``: extra frames put on the
    bus towards both nodes in period k (fuzzing); ``service_alive(k)``: False while the
    service is dead (it neither receives nor sends); ``on_service_frame``: sees every frame
    the service sends; ``node_key``: the node's FAULT_INJECT key (dbc/secoc.py)."""
    axis = build_axis(scenario, service=service)
    node = axis.sim_node(lockstep=False, key=node_key)
    svc = axis.service_node()
    sent: list[Frame] = []

    def send(frame: Frame) -> None:
        sent.append(frame)
        if on_service_frame is not None:
            on_service_frame(frame)

    driver = ServiceDriver(svc, send)
    up, down = Channel(to_service), Channel(to_node)
    run = Periods.of(axis)

    def period(k: int, t_s: float) -> float:
        extra = inject(k) if inject is not None else []
        up.send(k, [*node.begin_period(), *extra])
        if service_alive is None or service_alive(k):
            for frame in up.due(k):
                driver.receive(ReceivedFrame(t_s, *frame))
                run.note(svc)
            driver.tick(t_s)
            run.note(svc)
            down.send(k, [*sent, *extra])
            sent.clear()
        else:
            up.due(k)  # nobody listens
            down.send(k, extra)
        for frame in down.due(k):
            _deliver(node.handle, frame)
        return node.end_period()

    run_periods(axis, svc, run, period)
    return LoopResult(run.t_s, run.error_m, run.command, node, svc, up, down, run.comm_faults,
                      run.service_states, run.events)


def random_loss(rate: float, seed: int, ids: set[int] | None = None) -> Fate:
    """Lose each frame (of ``ids``, default all) independently with probability ``rate``."""
    rng = random.Random(seed)

    def fate(_k: int, frame: BusFrame) -> int | None:
        if ids is not None and frame[0] not in ids:
            return 0
        return None if rng.random() < rate else 0
    return fate


def outage(start_k: int, periods: int) -> Fate:
    """Nothing gets through for ``periods`` periods from ``start_k``."""
    def fate(k: int, _frame: BusFrame) -> int | None:
        return None if start_k <= k < start_k + periods else 0
    return fate


def random_delay(rate: float, max_periods: int, seed: int, ids: set[int] | None = None) -> Fate:
    """Delay each frame (of ``ids``) with probability ``rate`` by 1..max_periods periods: the
    later frames overtake it (reordering)."""
    rng = random.Random(seed)

    def fate(_k: int, frame: BusFrame) -> int | None:
        if ids is not None and frame[0] not in ids:
            return 0
        return rng.randint(1, max_periods) if rng.random() < rate else 0
    return fate
