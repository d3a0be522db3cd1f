"""The service's protocol logic (pure): sensor frames in, valve commands and status out.

The runtime (``service/runtime.py``) passes every received frame to
:meth:`ServiceNode.handle` and calls :meth:`ServiceNode.tick` regularly (at least every
1 ms), both with the wall time it read; nothing in here reads a clock.

Sample time. The node sends one SENSOR_DATA frame per period, so the service derives its
sample time from the 4-bit alive counters, not from the arrival time: the first frame is
t = 0, each valid frame advances t by the counter delta (mod 16, 1 when none was lost,
at most ``max_counter_delta``) times ``runtime.period_s``, and the pipeline is stepped
with ``periods = delta``.

A counter that jumps further ahead (``max_counter_delta`` < delta < 8: a WRONG_SEQUENCE
frame, rejected; the receiver takes its counter as the new reference) is a
resynchronisation: the counter no longer counts periods, so its raw delta is never added.
The next accepted frame advances t by

* for a real-time node (NODE_STATUS Lockstep = 0): the gap since the last stepped frame
  measured by the runtime clock, in the counter's phase (the count congruent to the
  counter difference mod 16 nearest to the clock's count), so the trajectory stays
  aligned with the axis;
* for a lockstep node (or before any NODE_STATUS): one period for every rejected frame
  plus its own delta from the new reference (a lockstep node sends one frame per period,
  so each frame is at least one period): at most ``max_counter_delta`` per frame.

After a sensor timeout the counter check restarts and the first frame after it advances t
by the same rule (one period for a lockstep node).

Safety. Every VALVE_CMD carries a finite setpoint in [-1, 1]: the pipeline's command is
clamped, and a non-finite one (NaN, +-inf) is replaced by 0 and counted
(:attr:`ServiceNode.nan_commands`).

Communication supervision (wall time passed in by the runtime):

* no valid sensor frame for ``runtime.sensor_timeout_s`` after the first one: state
  SAFE_STATE, CommFault.TIMEOUT, a HOLD command with setpoint 0 at once and then every
  ``runtime.safe_command_period_s`` (HOLD = spool to centre, which holds the position; our
  documented choice), and the counter check and the pipeline's estimators restart. The
  next valid frame returns to RUNNING by itself;
* frames lost (counter jumps, accepted or not): CommFault.DEGRADED for
  ``runtime.degraded_hold_s``, then OK again.
"""

import logging
import math
from collections import deque
from typing import NamedTuple

from dbc.codec import Codec
from dbc.e2e import BEHIND, CounterTx, E2EStatus
from dbc.messages import (
    AccommodationState,
    CommFault,
    ControllerKind,
    ControlWord,
    DetectedClass,
    FaultEstimate,
    FaultStatus,
    IsolatedFault,
    NodeState,
    NodeStatus,
    RejectCounts,
    Rejected,
    RejectReason,
    SensorData,
    ServiceState,
    ServiceStatus,
    ValveCommand,
)
from dbc.receiver import Receiver
from service.config import ServiceConfig
from service.fdi.decision import FdiStatus
from service.pipeline import Measurement, Pipeline, StepResult

log = logging.getLogger(__name__)

Frame = tuple[int, bytes]
"""(arbitration id, payload) of an 11-bit data frame to send."""

_CONTROLLER_KINDS = {"arc": ControllerKind.ARC, "pid": ControllerKind.PID}
_EPS_S = 1e-9
# members bound once (an Enum class attribute lookup costs ~0.1 us; these are per frame)
_INITIAL, _SOME_LOST = E2EStatus.INITIAL, E2EStatus.OK_SOME_LOST
_RUNNING, _SAFE_STATE = ServiceState.RUNNING, ServiceState.SAFE_STATE
_OK, _DEGRADED, _TIMEOUT = CommFault.OK, CommFault.DEGRADED, CommFault.TIMEOUT
_ACTIVE = ControlWord.ACTIVE
_NODE_ACTIVE = NodeState.ACTIVE


class FaultChange(NamedTuple):
    """One change of the service's fault status (what FAULT_STATUS reports), at service
    time ``t_s``: ``events`` names what changed (detection, isolation, cleared,
    accommodation_on/off, safe_stop, alarm_on/off); the other fields are the status after."""

    t_s: float
    events: tuple[str, ...]
    alarm: bool
    detected_class: str
    isolated: str
    accommodation: str
    size: float
    detection_time_s: float | None


FAULT_HISTORY_LENGTH = 1000
"""Fault status changes kept (the oldest are dropped; a service runs for months)."""

_HEALTHY_KEY: tuple[object, ...] = (False, DetectedClass.NONE, IsolatedFault.NONE, None, False)


def _change_events(old: tuple[object, ...], new: tuple[object, ...]) -> tuple[str, ...]:
    """What changed between two fault-status keys (alarm, detected, isolated,
    accommodating, safe stop)."""
    events = []
    if old[1] is DetectedClass.NONE and new[1] is not DetectedClass.NONE:
        events.append("detection")
    elif old[1] is not DetectedClass.NONE and new[1] is DetectedClass.NONE:
        events.append("cleared")
    elif old[1] is not new[1]:
        events.append("reclassified")
    if new[2] is not old[2] and new[2] is not IsolatedFault.NONE:
        events.append("isolation")
    if old[3] is None and new[3] is not None:
        events.append("accommodation_on")
    elif old[3] is not None and new[3] is None:
        events.append("accommodation_off")
    if new[4] and not old[4]:
        events.append("safe_stop")
    elif old[4] and not new[4]:
        events.append("safe_stop_released")
    if not events and old[0] != new[0]:
        events.append("alarm_on" if new[0] else "alarm_off")
    return tuple(events)


def safe_command(u: float) -> tuple[float, bool]:
    """(u clamped to [-1, 1], False), or (0.0, True) when u is not finite."""
    if not math.isfinite(u):
        return 0.0, True
    return min(max(u, -1.0), 1.0), False


class ServiceNode:
    """Protocol state machine around one :class:`Pipeline`."""

    def __init__(self, pipeline: Pipeline, cfg: ServiceConfig, codec: Codec) -> None:
        self.pipeline = pipeline
        self.cfg = cfg
        self.codec = codec
        self.controller = _CONTROLLER_KINDS[cfg.controller]
        # the node's heartbeat tells whether it runs in lockstep (see _gap_periods)
        accepted = {"SENSOR_DATA", "NODE_STATUS"}
        self.receiver = Receiver(codec, accepted, cfg.runtime.max_counter_delta)
        # the other messages of the contract (the node's status, fault injection, our own
        # frames) are not for the service: ignored without counting (Receiver.is_foreign)
        self._tx_command = CounterTx()
        self._tx_status = CounterTx()
        self._tx_fault = CounterTx()
        self._tx_estimate = CounterTx()
        self._last_fault_key: tuple[object, ...] | None = None
        self.fault_history: deque[FaultChange] = deque(maxlen=FAULT_HISTORY_LENGTH)
        """Every change of the fault status, oldest first (FAULT_HISTORY_LENGTH kept)."""
        self._next_fault_status_s = 0.0
        self.state = ServiceState.INIT
        self.comm_fault = CommFault.OK
        self._period_index = 0  # service sample time = index * period
        self._resync_frames = 0  # frames rejected as counter jumps since the last step
        self._last_counter: int | None = None  # counter of the receiver's reference frame
        self._echo_counter = 0  # counter of the last valid sensor frame (for HOLD commands)
        self._started = False
        self._last_valid_s: float | None = None
        self._degraded_until_s = -math.inf
        self._next_status_s: float | None = None
        self._next_safe_s = math.inf
        self._sensor_id = codec.frame_id("SENSOR_DATA")
        self.node_status: NodeStatus | None = None  # the node's last heartbeat
        self._period_s = cfg.runtime.period_s
        self.samples = 0
        self.timeouts = 0
        self.nan_commands = 0
        self.last_result: StepResult | None = None

    @property
    def t_s(self) -> float:
        """Service sample time of the last stepped frame [s]."""
        return self._period_index * self._period_s

    @property
    def rejected(self) -> RejectCounts:
        """Frames rejected so far (full counts)."""
        return self.receiver.counts

    def handle(
        self,
        t_wall_s: float,
        arbitration_id: int,
        data: bytes,
        *,
        is_extended: bool = False,
        is_remote: bool = False,
        is_error: bool = False,
    ) -> list[Frame]:
        """Process one received frame at wall time ``t_wall_s``; returns frames to send."""
        if self.receiver.is_foreign(arbitration_id, is_extended=is_extended, is_error=is_error):
            return []
        result = self.receiver.receive(
            arbitration_id, data, is_extended=is_extended, is_remote=is_remote, is_error=is_error
        )
        if isinstance(result, Rejected):
            log.debug("service rejected frame 0x%X: %s", arbitration_id, result.detail)
            if (result.reason is RejectReason.COUNTER
                    and self.receiver.status("SENSOR_DATA") is E2EStatus.WRONG_SEQUENCE):
                counter = data[1] & 0x0F
                delta = None if self._last_counter is None else (counter - self._last_counter) & 0x0F
                if delta is None or delta < BEHIND:
                    # a jump ahead: the receiver took this frame's counter as reference, and
                    # the next accepted frame's time comes from a resynchronisation
                    self._resync_frames += 1
                    self._last_counter = counter
                # else an old frame (delayed, reordered, replayed): ignored, reference kept
                self._set_degraded(t_wall_s)
                self._update_comm_fault(t_wall_s)
            return []
        if isinstance(result, SensorData):
            command = self._on_sensor(t_wall_s, result)
            return [command, *self._fault_frames()]
        if isinstance(result, NodeStatus):
            self.node_status = result
        return []

    def _fault_frames(self) -> list[Frame]:
        """FAULT_STATUS (+ FAULT_ESTIMATE) every fault_status_period_s of service time and
        at once when the fault status changes."""
        res = self.last_result
        fault = res.fault if res is not None else None
        if fault is None:
            return []
        key = (fault.alarm, fault.detected_class, fault.isolated, self.pipeline.accommodating,
               self.pipeline.safe_stop_position_m is not None)
        periodic = self.t_s + _EPS_S >= self._next_fault_status_s
        if key == self._last_fault_key and not periodic:
            return []
        if key != self._last_fault_key:
            old = _HEALTHY_KEY if self._last_fault_key is None else self._last_fault_key
            events = _change_events(old, key)
            if events:
                self.fault_history.append(FaultChange(
                    self.t_s, events, fault.alarm, fault.detected_class.name, fault.isolated.name,
                    self._accommodation_state().name, float(fault.size), fault.detection_time_s))
                log.warning("fault status: %s: %s %s (size %.4g) at service t=%.3f s",
                            ", ".join(events), fault.detected_class.name, fault.isolated.name,
                            fault.size, self.t_s)
        self._last_fault_key = key
        self._next_fault_status_s = self.t_s + self.cfg.runtime.fault_status_period_s
        return self.fault_frames_for(fault)

    def _accommodation_state(self) -> AccommodationState:
        if self.pipeline.safe_stop_position_m is not None:
            return AccommodationState.SAFE_STOP
        active = self.pipeline.accommodating is not None
        return AccommodationState.ACTIVE if active else AccommodationState.OFF

    def fault_frames_for(self, fault: FdiStatus) -> list[Frame]:
        """FAULT_STATUS and FAULT_ESTIMATE for ``fault`` (the recorder logs the same data)."""
        det = fault.detection_time_s if fault.detection_time_s is not None else 0.0
        size = fault.size if math.isfinite(fault.size) and abs(fault.size) < 3.4e38 else 0.0
        return [
            self.codec.encode(FaultStatus(
                self._tx_fault.next(), fault.detected_class, fault.isolated,
                self._accommodation_state(), fault.alarm, min(max(det, 0.0), 4294967.295))),
            self.codec.encode(FaultEstimate(self._tx_estimate.next(), fault.isolated, float(size))),
        ]

    def _on_sensor(self, t_wall_s: float, msg: SensorData) -> Frame:
        status = self.receiver.status_of(self._sensor_id)
        if not self._started:  # the very first frame: t = 0
            periods = 1
            self._started = True
        elif status is _INITIAL or self._last_counter is None:
            # first frame after a timeout: the estimators restarted; the sample time moves on
            # by the gap (periods = 1 for them)
            periods = 1
            self._period_index += self._gap_periods(t_wall_s, msg.counter, 1)
        elif self._resync_frames:
            delta = (msg.counter - self._last_counter) & 0x0F
            periods = self._gap_periods(t_wall_s, msg.counter, self._resync_frames + delta)
            self._period_index += periods
        else:
            periods = (msg.counter - self._last_counter) & 0x0F
            self._period_index += periods
        self._resync_frames = 0
        self._last_counter = msg.counter
        self._echo_counter = msg.counter
        self._last_valid_s = t_wall_s
        if status is _SOME_LOST:
            self._set_degraded(t_wall_s)
        t_s = self._period_index * self._period_s
        if self.state is not _RUNNING:
            if self.state is _SAFE_STATE:
                log.warning("sensor frames back at service t=%.3f s: running again", t_s)
            self.state = _RUNNING
            self._next_safe_s = math.inf
        self._update_comm_fault(t_wall_s)
        res = self.pipeline.step(t_s, Measurement(msg.position_m, msg.p1_pa, msg.p2_pa),
                                 periods=periods, node_active=msg.node_state is _NODE_ACTIVE)
        self.samples += 1
        self.last_result = res
        u = res.command
        if not -1.0 <= u <= 1.0:  # (NaN fails this too)
            u, bad = safe_command(u)
            if bad:
                self.nan_commands += 1
                log.error("non-finite command %r at service t=%.3f s: sent 0", res.command, t_s)
        return self.codec.encode(ValveCommand(self._tx_command.next(), msg.counter, _ACTIVE, u))

    def _gap_periods(self, t_wall_s: float, counter: int, lockstep_periods: int) -> int:
        """Sample periods since the last stepped frame when the counter cannot count them
        (after a timeout or a counter jump): for a node in real time the clock gives the gap
        and the counter its phase (the count n = delta (mod 16) nearest to the clock's), so
        the service's time and trajectory stay aligned with the node's. A node in lockstep
        (NODE_STATUS.Lockstep, or no heartbeat seen yet) has no clock to follow:
        ``lockstep_periods`` (one per frame received)."""
        st = self.node_status
        if self._last_valid_s is None or st is None or st.lockstep:
            return lockstep_periods
        est = (t_wall_s - self._last_valid_s) / self._period_s
        delta = (counter - self._echo_counter) & 0x0F  # from the last frame stepped
        return max(1, delta + 16 * round((est - delta) / 16))

    def _set_degraded(self, t_wall_s: float) -> None:
        if t_wall_s >= self._degraded_until_s:
            log.info("sensor frames lost: communication degraded")
        self._degraded_until_s = t_wall_s + self.cfg.runtime.degraded_hold_s

    def _update_comm_fault(self, t_wall_s: float) -> None:
        if self.state is _SAFE_STATE:
            self.comm_fault = _TIMEOUT
        elif t_wall_s < self._degraded_until_s:
            self.comm_fault = _DEGRADED
        else:
            self.comm_fault = _OK

    def tick(self, t_wall_s: float) -> list[Frame]:
        """Supervision at wall time ``t_wall_s``: timeout, safe-state commands, heartbeat."""
        rt = self.cfg.runtime
        frames: list[Frame] = []
        if (self.state is ServiceState.RUNNING and self._last_valid_s is not None
                and t_wall_s - self._last_valid_s > rt.sensor_timeout_s + _EPS_S):
            self._enter_safe_state(t_wall_s)
            frames.append(self.hold_frame())
        elif self.state is ServiceState.SAFE_STATE and t_wall_s + _EPS_S >= self._next_safe_s:
            frames.append(self.hold_frame())
            self._next_safe_s += rt.safe_command_period_s
            if self._next_safe_s <= t_wall_s:
                self._next_safe_s = t_wall_s + rt.safe_command_period_s
        self._update_comm_fault(t_wall_s)
        if self._next_status_s is None or t_wall_s + _EPS_S >= self._next_status_s:
            frames.append(self.status_frame())
            nxt = (t_wall_s if self._next_status_s is None else self._next_status_s)
            nxt += rt.status_period_s
            self._next_status_s = nxt if nxt > t_wall_s else t_wall_s + rt.status_period_s
        return frames

    def _enter_safe_state(self, t_wall_s: float) -> None:
        rt = self.cfg.runtime
        self.state = ServiceState.SAFE_STATE
        self.timeouts += 1
        log.warning("no valid sensor frame for %.1f ms: safe state (HOLD), service t=%.3f s",
                    rt.sensor_timeout_s * 1e3, self.t_s)
        self.receiver.reset("SENSOR_DATA")
        self.pipeline.reset()
        self._last_counter = None
        self._resync_frames = 0
        self._next_safe_s = t_wall_s + rt.safe_command_period_s

    def hold_frame(self) -> Frame:
        """A HOLD command (spool to centre) answering the last sensor counter seen."""
        return self.codec.encode(
            ValveCommand(self._tx_command.next(), self._echo_counter, ControlWord.HOLD, 0.0)
        )

    def status_frame(self, state: ServiceState | None = None) -> Frame:
        """SERVICE_STATUS with the current (or the given) state."""
        return self.codec.encode(
            ServiceStatus(
                counter=self._tx_status.next(),
                state=self.state if state is None else state,
                comm_fault=self.comm_fault,
                controller=self.controller,
                rejected=self.receiver.counts,
            )
        )

    def final_frames(self) -> list[Frame]:
        """For shutdown: a HOLD command (setpoint 0) and a SERVICE_STATUS with STOPPING."""
        frames = [self.hold_frame(), self.status_frame(ServiceState.STOPPING)]
        self.state = ServiceState.STOPPING
        return frames
