"""Thin I/O around :class:`ServiceNode`: a python-can bus and a clock, feeding the one
driver loop (``service/driver.py``).

Two ways to drive it:

- :meth:`ServiceRuntime.run` (the ``ehfdi service`` process, a bench thread): event
  driven, blocks in ``bus.recv`` until the next tick is due, so that every received
  frame is answered at once and :meth:`ServiceNode.tick` runs every ``tick_interval_s``
  (1 ms) even when the bus is silent (the sensor timeout, safe-state commands and the
  heartbeat depend on it), and not more often however many frames come. On a CPU so
  slow that a tick of every axis takes longer than ``TICK_SHARE`` of the interval
  (measured: its smoothed duration), the next tick is due that duration / ``TICK_SHARE``
  after the last one began instead: the ticks never take more than that share of the
  loop, the rest is the frames' (docs/cia408.md, "A CPU too slow for the tick");
- :meth:`ServiceRuntime.serve_pending` (the single-threaded in-process demo): handle
  every frame already waiting, without blocking, then tick once.

The clock is injectable: the lockstep demo passes the simulator's time so that the
service's timeouts are in simulated time there, exactly as the node's watchdog.

Several axes on one bus (``axes``): one driver per axis; a received frame goes to the axis
whose device has its id (each axis's ids follow its node id: ``dbc.database.node_database``
in the DBC profile, the CANopen COB-IDs in CiA 408), an id every device shares (the CiA
408 SYNC) to every axis, an id no axis has to the first (whose receiver counts it as
unknown); every tick ticks them all. An axis never sees another's frames.
"""

import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import can

from dbc.bus import send_frame
from dbc.frame import ReceivedFrame
from service.device import Frame
from service.driver import ServiceDriver
from service.node import ServiceNode

if TYPE_CHECKING:
    from service.recording.recorder import McapRecorder

log = logging.getLogger(__name__)

Clock = Callable[[], float]

TICK_SHARE = 0.25
"""The most of the loop's time the ticks take: on a CPU where a tick of every axis lasts
longer than ``TICK_SHARE * tick_interval_s``, the ticks are spaced by their duration /
``TICK_SHARE`` (with a tick due every interval regardless of its duration, a tick longer
than the interval left the frames one slot between two ticks each)."""

TICK_COST_SMOOTHING = 0.1
"""The weight of the last tick's duration in the smoothed one (a first-order filter: one
long tick, a recorder's batch sent in it, moves it by a tenth of its length; a CPU slow
for every tick stretches the interval within some 20 ticks)."""

_handling = threading.local()


def axis_being_handled() -> int | None:
    """The node id of the axis whose frame or tick this thread is handling, in a runtime of
    several axes (None otherwise): ``AxisLogFilter`` names it in every log line."""
    return getattr(_handling, "node_id", None)


class AxisLogFilter(logging.Filter):
    """Prefixes a record logged while a runtime of several axes handles one with "axis N:"
    (the service's messages do not know which axis they are about)."""

    def filter(self, record: logging.LogRecord) -> bool:
        node_id = axis_being_handled()
        if node_id is not None and not getattr(record, "axis_named", False):
            record.msg = f"axis {node_id}: {record.msg}"
            record.axis_named = True  # once, however many handlers filter it
        return True


@dataclass(slots=True)
class ServiceRuntimeStats:
    frames_received: int = 0
    frames_sent: int = 0
    send_errors: int = 0
    ticks: int = 0
    stretched_ticks: int = 0
    """Ticks due later than ``tick_interval_s`` after the one before (``TICK_SHARE``)."""


class ServiceRuntime:
    """Runs one :class:`ServiceNode` (or several axes') on one python-can bus (through one
    :class:`ServiceDriver` each)."""

    def __init__(self, bus: can.BusABC, node: ServiceNode, clock: Clock = time.monotonic,
                 tick_interval_s: float = 0.001, recorder: "McapRecorder | None" = None,
                 idle: Callable[[], None] | None = None, *,
                 axes: Sequence[tuple[ServiceNode, "McapRecorder | None"]] = ()) -> None:
        """``idle``: called by :meth:`run` right after a received frame was handled (its
        command sent): the loop's slack, e.g. for the real-time mode's garbage collection.
        ``axes``: further axes on the same bus, each a node and its recorder (or None);
        their ids must not overlap (ValueError)."""
        self.bus = bus
        self.idle = idle
        self.node = node
        self.clock = clock
        self.tick_interval_s = tick_interval_s
        self.stats = ServiceRuntimeStats()
        self.recorder = recorder
        self.driver = ServiceDriver(node, self.send, recorder)
        self.drivers = [self.driver] + [ServiceDriver(n, self.send, r) for n, r in axes]
        self._next_tick_s = -math.inf
        self._tick_cost_s = 0.0
        """The smoothed duration of a tick of every axis [s]."""
        self._route: dict[int, ServiceDriver] = {}
        self._shared: frozenset[int] = frozenset()
        if axes:
            self._shared = frozenset().union(*(d.node.device.shared_ids() for d in self.drivers))
            for d in self.drivers:
                for frame_id in d.node.device.frame_ids() - self._shared:
                    if frame_id in self._route:
                        raise ValueError(f"two axes use the id 0x{frame_id:03X}")
                    self._route[frame_id] = d

    def send(self, frame: Frame) -> bool:
        """Send one frame; a python-can error is counted and logged, never raised."""
        if send_frame(self.bus, *frame) is None:
            self.stats.send_errors += 1
            return False
        self.stats.frames_sent += 1
        return True

    def dispatch(self, msg: can.Message) -> None:
        """Hand one frame to its axis (or to every axis: the shared ids) as received: from
        the bus, or looped back (the SYNC the service itself sends, as SocketCAN's loopback
        delivers it to the service's receiving socket)."""
        self.stats.frames_received += 1
        frame = ReceivedFrame(self.clock(), msg.arbitration_id, bytes(msg.data),
                              msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame)
        if frame.arbitration_id in self._shared:
            for d in self.drivers:
                _handling.node_id = d.node.cfg.device.node_id
                d.receive(frame)
            _handling.node_id = None
            return
        driver = self._route.get(frame.arbitration_id, self.driver)
        if self._route:
            _handling.node_id = driver.node.cfg.device.node_id
        driver.receive(frame)
        _handling.node_id = None

    def tick(self) -> None:
        """Run every node's supervision now and send what it produces; the next tick is
        due ``tick_interval_s`` later, or the smoothed duration of a tick / ``TICK_SHARE``
        if that is longer (a slow CPU)."""
        now = self.clock()
        if not self._route:
            self.driver.tick(now)
        else:
            for d in self.drivers:
                _handling.node_id = d.node.cfg.device.node_id
                d.tick(now)
            _handling.node_id = None
        took_s = max(self.clock() - now, 0.0)
        self._tick_cost_s += TICK_COST_SMOOTHING * (took_s - self._tick_cost_s)
        spacing_s = self._tick_cost_s / TICK_SHARE
        self.stats.ticks += 1
        if spacing_s > self.tick_interval_s:
            self.stats.stretched_ticks += 1
        self._next_tick_s = now + max(self.tick_interval_s, spacing_s)

    def poll(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for one frame and handle it; then tick, unless a frame
        came and the next tick is not due yet (the supervision's time base is the
        millisecond: ticking after every frame cost a whole tick of every axis per frame,
        which on a slow CPU with several axes took most of the cycle). True if a frame
        came."""
        msg = self.bus.recv(timeout=max(timeout_s, 0.0))
        if msg is not None:
            self.dispatch(msg)
            if self.clock() < self._next_tick_s:
                return True
        self.tick()
        return msg is not None

    def serve_pending(self) -> int:
        """Handle every frame already received (no waiting), then tick; returns how many."""
        n = 0
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            self.dispatch(msg)
            n += 1
        self.tick()
        return n

    def stop(self) -> None:
        """Send every axis's shutdown frames (HOLD command, SERVICE_STATUS STOPPING)."""
        now = self.clock()
        for d in self.drivers:
            _handling.node_id = d.node.cfg.device.node_id if self._route else None
            d.stop(now)
        _handling.node_id = None

    def run(self, stop: threading.Event, duration_s: float | None = None) -> ServiceRuntimeStats:
        """Serve until ``stop`` is set (or ``duration_s`` of clock time); then :meth:`stop`."""
        deadline = None if duration_s is None else self.clock() + duration_s
        try:
            while not stop.is_set() and (deadline is None or self.clock() < deadline):
                if self.poll(max(self._next_tick_s - self.clock(), 0.0)) and \
                        self.idle is not None:
                    self.idle()
        finally:
            self.stop()
        return self.stats
