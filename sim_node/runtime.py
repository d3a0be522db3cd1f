"""Thin I/O around :class:`SimNode`: a python-can bus and the wall clock.

Two timing modes (``config/sim_node.yaml`` ``timing.mode``):

- ``realtime``: period k starts at the wall deadline t0 + k * period (drift free: the
  deadlines never accumulate the loop's own jitter); frames are received until the next
  deadline. Late periods are counted as overruns, never skipped.
- ``lockstep``: period k+1 starts as soon as the command answering sensor frame k has
  arrived, or after ``lockstep_timeout_s`` of wall time without it (then the node runs on
  with its watchdog in simulated time). Deterministic and as fast as the peer allows.

Several axes on one bus (``axes``): every period starts for all of them together; a
received frame goes to the axis whose codec has its id (an id no axis has to the first,
which counts it); lockstep waits until every axis is answered.
"""

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can

from dbc.bus import send_frame
from sim_node.config import TimingConfig
from sim_node.node import Frame, SimNode

log = logging.getLogger(__name__)

Clock = Callable[[], float]
MessageHook = Callable[[can.Message], None]
_LATE_DRAIN = 64  # at most this many waiting frames are handled by a late pump_until


@dataclass(slots=True)
class RuntimeStats:
    periods: int = 0
    overruns: int = 0
    lockstep_timeouts: int = 0
    send_errors: int = 0
    frames_received: int = 0


class NodeRuntime:
    """Runs one :class:`SimNode` on one python-can bus."""

    def __init__(self, bus: can.BusABC, node: SimNode, timing: TimingConfig,
                 clock: Clock = time.monotonic, *,
                 on_sent: MessageHook | None = None,
                 on_received: MessageHook | None = None,
                 idle: Callable[[], None] | None = None,
                 axes: Sequence[SimNode] = ()) -> None:
        """``on_sent``/``on_received``: optional hooks called with every frame sent
        (after ``bus.send`` returned) and received (before it is handled), for
        instrumentation such as latency measurements; keep them cheap. ``idle``: called
        by :meth:`run` right after a period's frames were sent (the slack before the
        command comes back), e.g. for the real-time mode's garbage collection. ``axes``:
        further simulated axes on the same bus (their ids must not overlap: ValueError)."""
        self.idle = idle
        self.nodes = [node, *axes]
        self._route: dict[int, SimNode] = {}
        if axes:
            for n in self.nodes:
                for frame_id in n.codec.frame_ids():
                    if frame_id in self._route:
                        raise ValueError(f"two axes use the id 0x{frame_id:03X}")
                    self._route[frame_id] = n
        self.bus = bus
        self.node = node
        self.timing = timing
        self.clock = clock
        self.on_sent = on_sent
        self.on_received = on_received
        self.stats = RuntimeStats()

    def send(self, frame: Frame) -> bool:
        """Send one frame; a python-can error is counted and logged, never raised."""
        msg = send_frame(self.bus, *frame)
        if msg is None:
            self.stats.send_errors += 1
            return False
        if self.on_sent is not None:
            self.on_sent(msg)
        return True

    def start_period(self) -> float:
        """Send the period's frames, then integrate it with the command in force (every
        axis); returns the first axis's u."""
        for n in self.nodes:
            for frame in n.begin_period():
                self.send(frame)
        u = self.node.end_period()
        for n in self.nodes[1:]:
            n.end_period()
        self.stats.periods += 1
        return u

    def _receive_one(self, timeout_s: float) -> bool:
        msg = self.bus.recv(timeout=max(timeout_s, 0.0))
        if msg is None:
            return False
        self.stats.frames_received += 1
        if self.on_received is not None:
            self.on_received(msg)
        for reply in self._route.get(msg.arbitration_id, self.node).handle(
            msg.arbitration_id,
            bytes(msg.data),
            is_extended=msg.is_extended_id,
            is_remote=msg.is_remote_frame,
            is_error=msg.is_error_frame,
        ):
            self.send(reply)
        return True

    def pump_until(self, deadline_s: float) -> None:
        """Handle received frames until the wall-clock deadline.

        Frames that have already arrived are handled even when the deadline has passed
        (a late period still uses the commands waiting for it), up to ``_LATE_DRAIN``
        frames so that a flooded bus cannot stall the period loop.
        """
        while True:
            remaining = deadline_s - self.clock()
            if remaining <= 0.0:
                for _ in range(_LATE_DRAIN):
                    if not self._receive_one(0.0):
                        break
                return
            self._receive_one(remaining)

    def pump_until_answered(self, timeout_s: float) -> bool:
        """Handle frames until the last sensor frame (of every axis) is answered; False on
        timeout."""
        deadline = self.clock() + timeout_s
        while any(n.answered_counter != n.last_sensor_counter for n in self.nodes):
            remaining = deadline - self.clock()
            if remaining <= 0.0:
                self.stats.lockstep_timeouts += 1
                return False
            self._receive_one(remaining)
        return True

    def run(self, stop: threading.Event, max_periods: int | None = None) -> RuntimeStats:
        """Run until ``stop`` is set (or ``max_periods``); then send a final status."""
        period = self.node.sim.period_s
        t0 = self.clock()
        k = 0
        try:
            while not stop.is_set() and (max_periods is None or k < max_periods):
                self.start_period()
                if self.idle is not None:
                    self.idle()
                k += 1
                if self.timing.mode == "lockstep":
                    self.pump_until_answered(self.timing.lockstep_timeout_s)
                else:
                    deadline = t0 + k * period
                    if self.clock() > deadline:
                        self.stats.overruns += 1
                    self.pump_until(deadline)
        finally:
            for n in self.nodes:
                self.send(n.status_frame())
        return self.stats
