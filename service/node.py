"""The service's protocol logic (pure): the axis's samples in, valve commands and the
service's own status out.

The driver (``service/driver.py``) passes every received frame to
:meth:`ServiceNode.handle` and calls :meth:`ServiceNode.tick` regularly (at least every
1 ms), both with the wall time it read; nothing in here reads a clock.

The axis is behind a device port (``service/device.py``: the DBC profile
``service/dbc_device.py``, the CiA 408 profile ``service/cia408_device.py``): it turns
frames into samples with their periods (how the sample time advances across lost frames,
counter jumps and outages is the profile's) and the service's commands into frames. The
node steps the pipeline once per sample at service time ``t = periods so far x
runtime.period_s`` and sends the service's own frames (SERVICE_STATUS, FAULT_STATUS,
FAULT_ESTIMATE, FAULT_CONFIDENCE).

The machine's permission for an active standstill test (its MACHINE_STATUS, which the
device port decodes: ``service/machine_permit.py``) becomes ``Pipeline.test_permitted``:
granted by a frame permitting it, withdrawn by a frame refusing it, by a rejected frame of
its id, or when none came for ``runtime.test_permit_timeout_s`` (wall time).

Safety. Every command carries a finite setpoint in [-1, 1]: the pipeline's command is
clamped, and a non-finite one (NaN, +-inf) is replaced by 0 and counted
(:attr:`ServiceNode.nan_commands`).

Communication supervision (wall time passed in by the runtime):

* no sample for ``runtime.sensor_timeout_s`` after the first one: state SAFE_STATE,
  CommFault.TIMEOUT, a HOLD command (spool to centre, which holds the position; our
  documented choice) at once and then every ``runtime.safe_command_period_s``, and the
  device's cycle count and the pipeline's estimators restart. The next sample returns to
  RUNNING by itself;
* frames lost (the device says so): CommFault.DEGRADED for ``runtime.degraded_hold_s``,
  then OK again.

Events. The pipeline's step result carries the fault events of each sample; the node adds
its communication events and keeps both of the last call in :attr:`ServiceNode.events`
(what the recorder logs and replay compares), and every fault-status change (an event, or
a change of the active test's state) in :attr:`ServiceNode.fault_history`.
"""

import logging
import math
from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

from dbc.codec import Codec
from dbc.e2e import CounterTx
from dbc.frame import ReceivedFrame
from dbc.messages import (
    CommFault,
    ControllerKind,
    FaultConfidence,
    FaultEstimate,
    FaultStatus,
    RejectCounts,
    ServiceState,
    ServiceStatus,
    TestState,
)
from service.config import ServiceConfig
from service.device import AxisSample, DevicePort, Frame, Measurement
from service.events import CommEvents, ServiceEvent
from service.fdi.decision import FdiStatus
from service.machine_permit import HeldPermit
from service.pipeline import Pipeline, StepResult

log = logging.getLogger(__name__)

__all__ = ["FAULT_HISTORY_LENGTH", "FaultChange", "Frame", "ServiceCounts", "ServiceNode",
           "StatusTx", "Supervision", "safe_command"]

_CONTROLLER_KINDS = {"arc": ControllerKind.ARC, "pid": ControllerKind.PID}
_EPS_S = 1e-9
# members bound once (an Enum class attribute lookup costs ~0.1 us; these are per frame)
_RUNNING, _SAFE_STATE = ServiceState.RUNNING, ServiceState.SAFE_STATE
_OK, _DEGRADED, _TIMEOUT = CommFault.OK, CommFault.DEGRADED, CommFault.TIMEOUT
_NO_EVENTS: tuple[ServiceEvent, ...] = ()


class FaultChange(NamedTuple):
    """One change of the service's fault status (what FAULT_STATUS reports), at service
    time ``t_s``: ``events`` the kinds of the fault events of that sample (detection,
    isolation, cleared, accommodation_on/off, safe_stop); the other fields are the status
    after them."""

    t_s: float
    events: tuple[str, ...]
    alarm: bool
    detected_class: str
    isolated: str
    accommodation: str
    size: float
    detection_time_s: float | None
    test_state: str = TestState.NONE.name
    """The active standstill test's state (FAULT_STATUS.TestState) after the change."""


FAULT_HISTORY_LENGTH = 1000
"""Fault status changes kept (the oldest are dropped; a service runs for months)."""


def safe_command(u: float) -> tuple[float, bool]:
    """(u clamped to [-1, 1], False), or (0.0, True) when u is not finite."""
    if not math.isfinite(u):
        return 0.0, True
    return min(max(u, -1.0), 1.0), False


@dataclass(slots=True)
class StatusTx:
    """The service's own status frames: their alive counters, when each is next due, and
    the active test's state FAULT_STATUS last reported (a change sends it at once)."""

    status: CounterTx = field(default_factory=CounterTx)
    fault: CounterTx = field(default_factory=CounterTx)
    estimate: CounterTx = field(default_factory=CounterTx)
    confidence: CounterTx | None = None
    """FAULT_CONFIDENCE's (None: a DBC without it, a log's from before it existed)."""
    next_status_s: float | None = None
    next_fault_status_s: float = 0.0
    test_state: TestState = TestState.NONE


@dataclass(slots=True)
class Supervision:
    """The communication supervision: the service's state, the communication fault, the
    times they change at, and the node's clock phase (late samples)."""

    state: ServiceState = ServiceState.INIT
    comm_fault: CommFault = CommFault.OK
    last_valid_s: float | None = None
    degraded_until_s: float = -math.inf
    next_safe_s: float = math.inf
    phase_s: float | None = None
    """The earliest clock lag of a sample seen."""
    events: CommEvents = field(default_factory=CommEvents)


@dataclass(slots=True)
class ServiceCounts:
    """What the node counted."""

    samples: int = 0
    timeouts: int = 0
    nan_commands: int = 0
    late_samples: int = 0


class ServiceNode:
    """Protocol state machine around one :class:`Pipeline` and one axis device."""

    def __init__(self, pipeline: Pipeline, cfg: ServiceConfig, codec: Codec,
                 device: DevicePort) -> None:
        """``codec``: the service's own status frames; ``device``: the axis's port."""
        self.pipeline = pipeline
        self.cfg = cfg
        self.codec = codec
        self.device: DevicePort = device
        self.controller = _CONTROLLER_KINDS[cfg.controller]
        self._tx = StatusTx(confidence=CounterTx() if codec.has_message("FAULT_CONFIDENCE")
                            else None)
        self._sup = Supervision()
        self.permit = HeldPermit(cfg.runtime.test_permit_timeout_s)
        """The machine's permission for an active test (``Pipeline.test_permitted``)."""
        self.counts = ServiceCounts()
        self.fault_history: deque[FaultChange] = deque(maxlen=FAULT_HISTORY_LENGTH)
        """Every change of the fault status, oldest first (FAULT_HISTORY_LENGTH kept)."""
        self.events: tuple[ServiceEvent, ...] = _NO_EVENTS
        """The events of the last :meth:`handle` or :meth:`tick` call."""
        self._period_index = 0  # service sample time = index * period
        self._period_s = cfg.runtime.period_s
        self.last_result: StepResult | None = None

    @property
    def state(self) -> ServiceState:
        """The service's state (RUNNING, SAFE_STATE...)."""
        return self._sup.state

    @property
    def comm_fault(self) -> CommFault:
        """The communication fault reported in SERVICE_STATUS."""
        return self._sup.comm_fault

    @property
    def samples(self) -> int:
        return self.counts.samples

    @property
    def timeouts(self) -> int:
        return self.counts.timeouts

    @property
    def nan_commands(self) -> int:
        return self.counts.nan_commands

    @property
    def late_samples(self) -> int:
        """Samples of a real-time node that arrived late (see ``_late``)."""
        return self.counts.late_samples

    @property
    def t_s(self) -> float:
        """Service sample time of the last sample [s]."""
        return self._period_index * self._period_s

    @property
    def rejected(self) -> RejectCounts:
        """Frames rejected so far (full counts)."""
        return self.device.rejected

    def handle(self, frame: ReceivedFrame) -> list[Frame]:
        """Process one received frame (at its wall time ``frame.t_s``); returns frames to
        send."""
        self.events = _NO_EVENTS
        got = self.device.receive(frame)
        if got is None:
            return []
        t_wall_s = frame.t_s
        if got.test_permit is not None:
            self.pipeline.test_permitted = self.permit.frame(t_wall_s, got.test_permit)
            return []
        if got.frames_lost:
            self._set_degraded(t_wall_s)
        if got.supply_pa is not None:
            self.pipeline.set_supply_pressure(self.t_s, got.supply_pa)
        sample = got.sample
        if sample is None:
            if got.frames_lost:
                self._update_comm_fault(t_wall_s)
            return []
        command = self._on_sample(t_wall_s, sample, got.timing_uncertain)
        return [command, *self._fault_frames()]

    def _on_sample(self, t_wall_s: float, s: AxisSample, timing_uncertain: bool) -> Frame:
        self._period_index += s.periods
        sup = self._sup
        sup.last_valid_s = t_wall_s
        t_s = self._period_index * self._period_s
        if sup.state is not _RUNNING:
            if sup.state is _SAFE_STATE:
                log.warning("sensor frames back at service t=%.3f s: running again", t_s)
            sup.state = _RUNNING
            sup.next_safe_s = math.inf
        if self._late(t_wall_s) or timing_uncertain:
            self.counts.late_samples += 1
            self._set_degraded(t_wall_s)
            self.pipeline.late_sample(t_s)
        self._update_comm_fault(t_wall_s)
        self.pipeline.test_permitted = self.permit.check(t_wall_s)
        # the first sample after a restart: the estimators restarted, one period for them
        res = self.pipeline.step(t_s, Measurement(s.position_m, s.p1_pa, s.p2_pa, s.reference_mark),
                                 periods=1 if s.restarted else s.periods,
                                 node_active=s.node_active, spool=s.spool_position)
        self.counts.samples += 1
        self.last_result = res
        comm = sup.events.update(sup.comm_fault, sup.state)
        self.events = res.events + comm if comm else res.events
        u = res.command
        if not -1.0 <= u <= 1.0:  # (NaN fails this too)
            u, bad = safe_command(u)
            if bad:
                self.counts.nan_commands += 1
                log.error("non-finite command %r at service t=%.3f s: sent 0", res.command, t_s)
        return self.device.command(u)

    def _late(self, t_wall_s: float) -> bool:
        """Did this sample of a real-time node arrive late? Its clock lag (arrival minus
        sample time) is compared with the earliest lag seen, which follows a clock up to
        0.1 % slower than the node's: more than ``runtime.late_threshold_s`` behind, and the
        command answering it reaches the node after its next period began
        (docs/bus_faults.md, "Late samples"). A lockstep node waits for the command: never."""
        limit = self.cfg.runtime.late_threshold_s
        if limit <= 0.0 or not self.device.peer_in_real_time():
            return False
        lag = t_wall_s - self._period_index * self._period_s
        phase = self._sup.phase_s
        if phase is None or lag < phase:
            self._sup.phase_s = lag
            return False
        self._sup.phase_s = phase + 1e-3 * self._period_s
        return lag - phase > limit

    def _fault_frames(self) -> list[Frame]:
        """FAULT_STATUS (+ FAULT_ESTIMATE, FAULT_CONFIDENCE) every fault_status_period_s of
        service time and at once when the fault status changes (the sample has fault
        events, or the active test's state changed)."""
        res = self.last_result
        fault = res.fault if res is not None else None
        if fault is None or res is None:
            return []
        test_changed = res.test_state is not self._tx.test_state
        changed = bool(res.events) or test_changed
        if not changed and self.t_s + _EPS_S < self._tx.next_fault_status_s:
            return []
        if changed:
            self._fault_change(fault, res, test_changed)
        self._tx.next_fault_status_s = self.t_s + self.cfg.runtime.fault_status_period_s
        return self.fault_frames_for(fault, res)

    def _fault_change(self, fault: FdiStatus, res: StepResult, test_changed: bool) -> None:
        """A change of the fault status: in the history and the log."""
        kinds = tuple(str(e.kind) for e in res.events)
        test = res.test_state.name
        self._tx.test_state = res.test_state
        self.fault_history.append(FaultChange(
            self.t_s, kinds, fault.alarm, fault.detected_class.name, fault.isolated.name,
            res.accommodation.name, float(fault.size), fault.detection_time_s, test))
        what = ", ".join((*kinds, f"active test {test}") if test_changed else kinds)
        log.warning("fault status: %s: %s %s (size %.4g) at service t=%.3f s", what,
                    fault.detected_class.name, fault.isolated.name, fault.size, self.t_s)

    def fault_frames_for(self, fault: FdiStatus, res: StepResult) -> list[Frame]:
        """FAULT_STATUS, FAULT_ESTIMATE and FAULT_CONFIDENCE for ``fault`` (the recorder
        logs the same data)."""
        det = fault.detection_time_s if fault.detection_time_s is not None else 0.0
        size = fault.size if math.isfinite(fault.size) and abs(fault.size) < 3.4e38 else 0.0
        kind = self.pipeline.test_kind
        frames = [
            self.codec.encode(FaultStatus(
                self._tx.fault.next(), fault.detected_class, fault.isolated,
                res.accommodation, fault.alarm, min(max(det, 0.0), 4294967.295),
                res.test_state)),
            self.codec.encode(FaultEstimate(
                self._tx.estimate.next(), fault.isolated, float(size),
                min(self.pipeline.accommodation.position_uncertainty_m, 0.0255), kind)),
        ]
        if self._tx.confidence is not None:
            c = fault.confidence
            frames.append(self.codec.encode(FaultConfidence(
                self._tx.confidence.next(), fault.isolated,
                min(max(c, 0.0), 1.0) if math.isfinite(c) else 0.0)))
        return frames

    def _set_degraded(self, t_wall_s: float) -> None:
        if t_wall_s >= self._sup.degraded_until_s:
            log.info("sensor frames lost: communication degraded")
        self._sup.degraded_until_s = t_wall_s + self.cfg.runtime.degraded_hold_s

    def _update_comm_fault(self, t_wall_s: float) -> None:
        sup = self._sup
        if sup.state is _SAFE_STATE:
            sup.comm_fault = _TIMEOUT
        elif t_wall_s < sup.degraded_until_s:
            sup.comm_fault = _DEGRADED
        else:
            sup.comm_fault = _OK

    def tick(self, t_wall_s: float) -> list[Frame]:
        """Supervision at wall time ``t_wall_s``: timeout, safe-state commands, heartbeat."""
        rt = self.cfg.runtime
        frames: list[Frame] = self.device.tick(t_wall_s)
        self.pipeline.test_permitted = self.permit.check(t_wall_s)
        if (self._sup.state is _RUNNING and self._sup.last_valid_s is not None
                and t_wall_s - self._sup.last_valid_s > rt.sensor_timeout_s + _EPS_S):
            self._enter_safe_state(t_wall_s)
            frames.append(self.hold_frame())
        elif self._sup.state is _SAFE_STATE and t_wall_s + _EPS_S >= self._sup.next_safe_s:
            frames.append(self.hold_frame())
            self._sup.next_safe_s += rt.safe_command_period_s
            if self._sup.next_safe_s <= t_wall_s:
                self._sup.next_safe_s = t_wall_s + rt.safe_command_period_s
        self._update_comm_fault(t_wall_s)
        self.events = self._sup.events.update(self._sup.comm_fault, self._sup.state)
        if self._tx.next_status_s is None or t_wall_s + _EPS_S >= self._tx.next_status_s:
            frames.append(self.status_frame())
            nxt = (t_wall_s if self._tx.next_status_s is None else self._tx.next_status_s)
            nxt += rt.status_period_s
            self._tx.next_status_s = nxt if nxt > t_wall_s else t_wall_s + rt.status_period_s
        return frames

    def _enter_safe_state(self, t_wall_s: float) -> None:
        rt = self.cfg.runtime
        self._sup.state = _SAFE_STATE
        self.counts.timeouts += 1
        log.warning("no valid sensor frame for %.1f ms: safe state (HOLD), service t=%.3f s",
                    rt.sensor_timeout_s * 1e3, self.t_s)
        self.device.restart()
        self.pipeline.reset()
        self._sup.phase_s = None  # the node's phase is found afresh
        self._sup.next_safe_s = t_wall_s + rt.safe_command_period_s

    def hold_frame(self) -> Frame:
        """A HOLD command (spool to centre) answering the last sample."""
        return self.device.hold()

    def status_frame(self, state: ServiceState | None = None) -> Frame:
        """SERVICE_STATUS with the current (or the given) state."""
        return self.codec.encode(
            ServiceStatus(
                counter=self._tx.status.next(),
                state=self._sup.state if state is None else state,
                comm_fault=self._sup.comm_fault,
                controller=self.controller,
                rejected=self.device.rejected,
            )
        )

    def final_frames(self) -> list[Frame]:
        """For shutdown: a HOLD command (setpoint 0) and a SERVICE_STATUS with STOPPING."""
        frames = [self.hold_frame(), self.status_frame(ServiceState.STOPPING)]
        self._sup.state = ServiceState.STOPPING
        return frames
