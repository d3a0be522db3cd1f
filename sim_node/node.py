"""The valve node's protocol logic (pure): commands, watchdog, status, fault injection.

The node is stepped by its runtime with explicit simulated time. One period k:

1. :meth:`SimNode.begin_period` returns the frames to send at t_k: the sensor frame
   (reading at t_k) and, when due, the supply reading (SUPPLY_DATA: the mean of the
   transducer's readings since the last one, which averages the pump ripple out; none when
   the node has no supply transducer, ``supply_period_s`` 0), the status heartbeat and the
   machine's permission for active tests (MACHINE_STATUS: the node stands in for the
   machine's controller too, ``sim_node/machine.py``);
2. :meth:`SimNode.handle` is called for every frame received during the period;
3. :meth:`SimNode.end_period` applies the latest valid command (zero-order hold) with the
   watchdog, and integrates the plant over [t_k, t_k+1].

So the command answering sensor frame k acts on [t_k+1, t_k+2]: one period of transport
delay, the same in real-time and lockstep mode.
"""

import hmac
import logging
import math
import time
from collections.abc import Callable

from dbc.codec import Codec
from dbc.database import contract_frame_id
from dbc.e2e import CounterTx
from dbc.messages import (
    ControlWord,
    FaultInject,
    FaultInjectAck,
    FaultKind,
    FaultReaction,
    InjectAction,
    InjectResult,
    NodeState,
    NodeStatus,
    Rejected,
    SensorData,
    SupplyData,
    ValveCommand,
)
from dbc.receiver import Receiver
from dbc.secoc import FreshnessCheck, load_key, mac24
from sim_node.config import MachineConfig, NodeConfig
from sim_node.faults import FaultSpec, check_magnitude
from sim_node.machine import MachineStandIn
from sim_node.simulator import Simulator

log = logging.getLogger(__name__)

Frame = tuple[int, bytes]


class MarkSwitch:
    """The axis' reference (index) mark: a switch at a fixed rod position that the true rod
    trips when it passes (whatever the position reading says)."""

    def __init__(self, mark_m: float) -> None:
        self.mark_m = mark_m
        self._last_m: float | None = None

    def passed(self, x_true_m: float) -> bool:
        """Whether the rod passed the mark since the last call."""
        last, self._last_m = self._last_m, x_true_m
        return last is not None and last != x_true_m and (
            (last - self.mark_m) * (x_true_m - self.mark_m) <= 0.0)


class SupplyAverage:
    """SUPPLY_DATA every ``period_s``: the mean of the transducer's readings since the last
    one (which averages the pump ripple out)."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._tx = CounterTx()
        self._next_s = 0.0
        self._sum_pa, self._readings = 0.0, 0

    def add(self, t_s: float, reading_pa: float) -> SupplyData | None:
        """The reading at ``t_s``; the frame's message when one is due."""
        self._sum_pa += reading_pa
        self._readings += 1
        if t_s + 1e-9 < self._next_s:
            return None
        msg = SupplyData(self._tx.next(), self._sum_pa / self._readings)
        self._sum_pa, self._readings = 0.0, 0
        self._next_s = t_s + self.period_s
        return msg


class InjectionGate:
    """Which FAULT_INJECT requests the node takes: injection enabled, from the tool's id
    and, with a key, authenticated (SecOC: the MAC over the payload and the full freshness
    value, the freshness not stale). Counts the refusals by InjectResult name."""

    def __init__(self, cfg: NodeConfig, codec: Codec, key: bytes | None,
                 wall_clock: Callable[[], float]) -> None:
        """``key``: default from ``cfg.injection_key_file``; ``wall_clock``: the clock the
        requests' freshness values are checked against."""
        self.enabled = cfg.injection_enabled
        self.key = key if key is not None else (
            load_key(cfg.injection_key_file) if cfg.injection_key_file else None)
        self.freshness = FreshnessCheck(cfg.injection_freshness_window_s, wall_clock)
        self._inject_id = codec.frame_id("FAULT_INJECT")
        # cfg.injection_id is node 1's; an axis with another node id accepts the tool's
        # request on the id moved as FAULT_INJECT's own (dbc.database.node_database)
        self._tool_id = cfg.injection_id + self._inject_id - contract_frame_id("FAULT_INJECT")
        self.refused: dict[str, int] = {}

    def check(self, req: FaultInject, arbitration_id: int, data: bytes) -> InjectResult | None:
        """Why ``req`` (received on ``arbitration_id`` as ``data``) is refused; None: taken
        (its freshness value accepted)."""
        if not self.enabled:
            return InjectResult.INJECTION_DISABLED
        if arbitration_id != self._tool_id:
            return InjectResult.WRONG_SENDER
        if self.key is not None:
            fv = self.freshness.rebuild(req.freshness)
            if not hmac.compare_digest(mac24(self.key, self._inject_id, data, fv).to_bytes(3, "big"),
                                       req.mac.to_bytes(3, "big")):
                return InjectResult.BAD_MAC
            if not self.freshness.fresh(fv):
                return InjectResult.STALE_FRESHNESS
            self.freshness.accept(fv)
        return None

    def refuse(self, result: InjectResult) -> None:
        self.refused[result.name] = self.refused.get(result.name, 0) + 1
        log.warning("fault injection refused: %s", result.name)


class SimNode:
    """Protocol state machine around one :class:`Simulator`."""

    def __init__(self, sim: Simulator, cfg: NodeConfig, codec: Codec, lockstep: bool,
                 key: bytes | None = None, wall_clock: Callable[[], float] = time.time, *,
                 machine: MachineConfig | None = None) -> None:
        """``key``: the FAULT_INJECT key (default: from ``cfg.injection_key_file``);
        ``wall_clock``: the clock the requests' freshness values are checked against;
        ``machine``: the machine's controller the node stands in for (default: granting the
        permission for active tests every 10 ms)."""
        self.sim = sim
        self._gate = InjectionGate(cfg, codec, key, wall_clock)
        self.cfg = cfg
        self.codec = codec
        self.lockstep = lockstep
        self.state = NodeState.DISABLED
        self.fault_reaction = FaultReaction.NONE
        accepted = {"VALVE_CMD", "FAULT_INJECT"}
        self.receiver = Receiver(codec, accepted, cfg.max_counter_delta)
        # other messages of the contract (the node's own, the service's status) are not for
        # it: ignored without counting (Receiver.is_foreign)
        self._tx_sensor = CounterTx()
        self._tx_status = CounterTx()
        self._supply = SupplyAverage(cfg.supply_period_s)
        self._setpoint = 0.0
        self._last_valid_s = -math.inf
        self._next_status_s = 0.0
        self.last_sensor_counter = -1
        self.answered_counter = -1
        self.commands_ok = 0
        self.watchdog_trips = 0
        self.mark = MarkSwitch(cfg.reference_mark_m) if cfg.reference_mark_m is not None else None
        self.machine = MachineStandIn(codec, machine if machine is not None else MachineConfig())

    @property
    def t_s(self) -> float:
        return self.sim.t_s

    @property
    def injections_refused(self) -> dict[str, int]:
        """Fault injection requests refused, by InjectResult name."""
        return self._gate.refused

    def begin_period(self) -> list[Frame]:
        """Frames to send at the start of the period: sensor data, and status when due."""
        reading = self.sim.measure()
        counter = self._tx_sensor.next()
        self.last_sensor_counter = counter
        self.answered_counter = -1
        frames = [
            self.codec.encode(
                SensorData(counter, self.state, reading.position_m, reading.p1_pa, reading.p2_pa,
                           self.mark is not None and self.mark.passed(self.sim.state.position_m))
            )
        ]
        if self.cfg.supply_period_s > 0.0:
            supply = self._supply.add(self.t_s, self.sim.supply_reading_pa())
            if supply is not None:
                frames.append(self.codec.encode(supply))
        if self.t_s + 1e-9 >= self._next_status_s:
            frames.append(self.status_frame())
            self._next_status_s = self.t_s + self.cfg.status_period_s
        frames += self.machine.frames(self.t_s)
        return frames

    def status_frame(self) -> Frame:
        return self.codec.encode(
            NodeStatus(
                counter=self._tx_status.next(),
                state=self.state,
                fault_reaction=self.fault_reaction,
                injection_enabled=self.cfg.injection_enabled,
                lockstep=self.lockstep,
                rejected=self.receiver.counts,
            )
        )

    def handle(
        self,
        arbitration_id: int,
        data: bytes,
        *,
        is_extended: bool = False,
        is_remote: bool = False,
        is_error: bool = False,
    ) -> list[Frame]:
        """Process one received frame; returns frames to send in reply (acks)."""
        if self.receiver.is_foreign(arbitration_id, is_extended=is_extended, is_error=is_error):
            return []
        result = self.receiver.receive(
            arbitration_id, data, is_extended=is_extended, is_remote=is_remote, is_error=is_error
        )
        if isinstance(result, Rejected):
            log.debug("node rejected frame 0x%X: %s", arbitration_id, result.detail)
            return []
        if isinstance(result, ValveCommand):
            self._on_command(result)
            return []
        if isinstance(result, FaultInject):
            return [self.codec.encode(self._on_inject(result, arbitration_id, data))]
        return []

    def _on_command(self, cmd: ValveCommand) -> None:
        self.commands_ok += 1
        self.answered_counter = cmd.sensor_counter
        self._last_valid_s = self.t_s
        word = cmd.control_word
        if word is ControlWord.ACTIVE:
            self._setpoint = cmd.spool_setpoint
            self.state = NodeState.ACTIVE
            self.fault_reaction = FaultReaction.NONE
        else:
            self._setpoint = 0.0
            if word is ControlWord.RESET_FAULT:
                self.fault_reaction = FaultReaction.NONE
                self.state = NodeState.DISABLED
            elif self.fault_reaction is FaultReaction.NONE:
                self.state = NodeState.HOLD if word is ControlWord.HOLD else NodeState.DISABLED

    def _on_inject(self, req: FaultInject, arbitration_id: int, data: bytes) -> FaultInjectAck:
        def ack(result: InjectResult) -> FaultInjectAck:
            if result is not InjectResult.ACCEPTED:
                self._gate.refuse(result)
            return FaultInjectAck(req.kind, req.action, result, req.freshness,
                                  self.sim.faults.active_mask())

        refused = self._gate.check(req, arbitration_id, data)
        if refused is not None:
            return ack(refused)
        if req.action is InjectAction.CLEAR_ALL:
            self.sim.clear(None)
        elif req.action is InjectAction.CLEAR:
            self.sim.clear(req.kind)
        else:
            try:
                check_magnitude(req.kind, req.magnitude)
            except ValueError as exc:
                log.info("fault injection rejected: %s", exc)
                return ack(InjectResult.BAD_MAGNITUDE)
            self.sim.inject(FaultSpec(FaultKind(req.kind), req.magnitude, req.ramp_s))
        log.info("fault %s %s at t=%.3f s", req.action.name, req.kind.name, self.t_s)
        return ack(InjectResult.ACCEPTED)

    def spool_command(self) -> float:
        """The command in force for the coming period, after the watchdog (fail-safe: 0)."""
        if self.state is NodeState.ACTIVE and self.t_s - self._last_valid_s > self.cfg.watchdog_s + 1e-9:
            self.state = NodeState.FAULT_HOLD
            self.fault_reaction = FaultReaction.COMMAND_TIMEOUT_CENTRE
            self.watchdog_trips += 1
            log.warning("watchdog: no valid command for %.1f ms, spool to centre",
                        self.cfg.watchdog_s * 1e3)
        if self.state is NodeState.ACTIVE:
            return self._setpoint
        return 0.0

    def end_period(self) -> float:
        """Apply the command (ZOH) and integrate the plant over one period; returns u."""
        u = self.spool_command()
        self.sim.step(u)
        return u
