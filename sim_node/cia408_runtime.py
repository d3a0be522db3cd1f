"""Thin I/O around :class:`CiA408Valve`: a python-can bus and a clock.

Two timing modes, as for the DBC node (``sim_node/runtime.py``):

- ``realtime``: the plant runs on the valve's own clock, one plant period per wall period
  (drift-free deadlines); every frame is handled when it arrives, so a SYNC is answered
  with the TPDOs sampled at that moment, as a real valve's electronics do;
- ``lockstep``: the valve waits for the master's SYNC; each SYNC is answered, then the
  plant integrates the cycle (``cycle_periods`` plant periods) with the spool demand in
  force, so a run is deterministic and as fast as the master allows.

Lockstep on a loaded machine: when this process was descheduled, several SYNCs wait in the
receive queue. Each one is still one cycle of the plant (the master's model runs on the
SYNC count): the later ones stay queued until the cycle of the first is integrated.
(Answering them all from one plant state and integrating once put the plant behind the
master by every such cycle, 0.2 s in 6 s, and the service raised decisions on a healthy
valve.) And a SYNC whose successor is already waiting is not answered with TPDOs: a real
valve's electronics answer within microseconds, so TPDOs sent a cycle or more late are an
artefact of this process's scheduling, and the master would take the first of them for the
answer to its latest SYNC (a stale position with the newest time). Withheld, they are what
a master sees of a valve whose answers missed their cycle: a missed cycle, counted there
(``late_answers`` here). The same holds for an answer that would leave later than the
synchronous window after its SYNC arrived (by the bus's receive timestamp, ``time.time``
based as python-can's are): CiA 301's 0x1007, outside which a device sends no synchronous
PDO, in the valve's dictionary; the master writes it at boot (``device.sync_window_fraction``
of the cycle, half by default): later, its next SYNC may be out first and it would read
the answer as the answer to that one. Both checks need a master on its own clock:
``ehfdi sim-node`` makes them (``answer_in_time``); the in-process demo (one thread, no
wall time, never two SYNCs waiting) answers every SYNC.

The process stands in for the machine's controller too (``machine``): its MACHINE_STATUS,
the permission for the service's active tests, goes out in the plant periods
(``sim_node/machine.py``; docs/cia408.md, "The machine's permission").
"""

import collections
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import can

from dbc import cia408 as co
from dbc.bus import send_frame
from sim_node.cia408_valve import CiA408Valve, Frame
from sim_node.machine import MachineStandIn

log = logging.getLogger(__name__)

Clock = Callable[[], float]


@dataclass(slots=True)
class ValveRuntimeStats:
    periods: int = 0
    overruns: int = 0
    send_errors: int = 0
    frames_received: int = 0
    idle_timeouts: int = 0
    late_answers: int = 0  # lockstep: SYNCs superseded or answered late: TPDOs withheld


class ValveRuntime:
    """Runs one :class:`CiA408Valve` on one python-can bus."""

    def __init__(self, bus: can.BusABC, valve: CiA408Valve, *, lockstep: bool,
                 cycle_periods: int = 1, clock: Clock = time.monotonic,
                 lockstep_timeout_s: float = 1.0, answer_in_time: bool = False,
                 wall_clock: Clock = time.time, machine: MachineStandIn | None = None) -> None:
        """``machine``: the machine's controller this process stands in for too (its
        MACHINE_STATUS sent in the plant periods; None: none)."""
        self.machine = machine
        self.bus = bus
        self.valve = valve
        self.lockstep = lockstep
        self.cycle_periods = cycle_periods
        self.clock = clock
        self.lockstep_timeout_s = lockstep_timeout_s
        self.answer_in_time = answer_in_time
        self.wall_clock = wall_clock
        self.stats = ValveRuntimeStats()
        self._synced = False  # lockstep: a SYNC was handled since the last integration
        # frames read ahead of their turn (lockstep: a SYNC waiting behind the one handled)
        self._ahead: collections.deque[can.Message] = collections.deque()

    def send(self, frame: Frame) -> None:
        if send_frame(self.bus, *frame) is None:
            self.stats.send_errors += 1

    def boot(self) -> None:
        """Power on: the boot-up message."""
        for f in self.valve.boot():
            self.send(f)

    def handle_message(self, msg: can.Message) -> None:
        self.stats.frames_received += 1
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        answer = True
        if msg.arbitration_id == co.SYNC_COB_ID:
            self._synced = True
            if self.valve.nmt_state == "OPERATIONAL" and self._answer_late(msg):
                answer = False
                self.stats.late_answers += 1
        for f in self.valve.handle(self.valve.sim.t_s, msg.arbitration_id, bytes(msg.data),
                                   answer=answer):
            self.send(f)

    def _answer_late(self, sync: can.Message) -> bool:
        """Lockstep against a master on its own clock (``answer_in_time``): would the answer
        to ``sync`` come too late (a later SYNC already waiting, or later than the valve's
        synchronous window after it arrived)?"""
        if not (self.lockstep and self.answer_in_time):
            return False
        window = self.valve.sync_window_s
        if window is not None and sync.timestamp > 0.0 and \
                self.wall_clock() - sync.timestamp > window:
            return True
        return self._sync_superseded()

    def _sync_superseded(self) -> bool:
        """Lockstep: is a later SYNC already waiting? (What has arrived is read ahead.)"""
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            self._ahead.append(msg)
        return any(m.arbitration_id == co.SYNC_COB_ID and not m.is_extended_id
                   for m in self._ahead)

    def _recv(self, timeout_s: float) -> can.Message | None:
        if self._ahead:
            return self._ahead.popleft()
        return self.bus.recv(timeout=timeout_s)

    def pump_pending(self) -> int:
        """Handle every frame already received; returns how many. In lockstep, a SYNC
        after the one already handled ends it and is kept for the next cycle."""
        n = 0
        while (msg := self._recv(0.0)) is not None:
            if self.lockstep and self._synced and msg.arbitration_id == co.SYNC_COB_ID:
                self._ahead.appendleft(msg)
                break
            self.handle_message(msg)
            n += 1
        return n

    def step_period(self) -> None:
        self._synced = False  # the cycle of the SYNC handled is under way
        t_s = self.valve.sim.t_s
        for f in self.valve.tick(t_s):
            self.send(f)
        if self.machine is not None:
            for f in self.machine.frames(t_s):
                self.send(f)
        self.valve.end_period()
        self.stats.periods += 1

    def integrate_cycle(self) -> None:
        """Lockstep: the plant periods of one SYNC cycle."""
        for _ in range(self.cycle_periods):
            self.step_period()

    def _apply_faults(self, faults: list[tuple[float, str]]) -> None:
        f = self.valve.faults
        while faults and faults[0][0] <= self.valve.sim.t_s + 1e-9:
            _, kind = faults.pop(0)
            log.warning("device fault %s at t=%.3f s", kind, self.valve.sim.t_s)
            if kind == "emcy":
                f.device_fault = True
            elif kind == "heartbeat-stop":
                f.heartbeat_stopped = True
            elif kind == "tpdo-drop":
                f.tpdo_drop = True
            elif kind == "tpdo-stale":
                f.tpdo_stale = True
            elif kind == "spool-jam":
                f.spool_jammed = self.valve.spool_actual()

    def serve(self, stop: threading.Event, max_periods: int | None = None,
              device_faults: list[tuple[float, str]] | None = None) -> ValveRuntimeStats:
        """Run until ``stop`` is set (or ``max_periods`` plant periods); ``device_faults``:
        (simulated time, kind) of the valve's own faults (``ehfdi sim-node --device-fault``)."""
        period = self.valve.sim.period_s
        faults = list(device_faults or [])
        t0 = self.clock()
        k = 0
        while not stop.is_set() and (max_periods is None or k < max_periods):
            self._apply_faults(faults)
            if self.lockstep:
                deadline = self.clock() + self.lockstep_timeout_s
                while not self._synced and not stop.is_set():
                    remaining = deadline - self.clock()
                    if remaining <= 0.0:
                        self.stats.idle_timeouts += 1
                        # no SYNC (the master is not cycling, NMT stopped): time goes on
                        break
                    msg = self._recv(min(remaining, 0.05))
                    if msg is not None:
                        self.handle_message(msg)
                self.pump_pending()
                self.integrate_cycle()
                k += self.cycle_periods
                continue
            self.step_period()
            k += 1
            deadline = t0 + k * period
            if self.clock() > deadline:
                self.stats.overruns += 1
            while (remaining := deadline - self.clock()) > 0.0:
                msg = self.bus.recv(timeout=remaining)
                if msg is not None:
                    self.handle_message(msg)
            self.pump_pending()
        return self.stats
