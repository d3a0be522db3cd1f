"""The service's MCAP recorder: a bounded queue on the hot path, a writer *process* off it.

Hot path (:meth:`McapRecorder.rx`, ``tx``, ``tick``, ``sample``): append a small tuple to
a ``collections.deque`` (no I/O, no JSON; one thread: the loop's). When the queue
holds ``queue_size`` records the record is dropped and counted instead of blocking the
control loop (runs in simulated time, which have no deadline, wait instead: ``lossless``);
events (detection, isolation, accommodation, communication) and the report of each finished
active test (``Pipeline.test_reports``, each logged once, when it appears) go to their own
queue and are never dropped.

At :meth:`McapRecorder.flush` (the driver's, after a tick's frames went out: in the live
loop the command went out before), when ``batch_items`` (64) records wait or
``batch_interval_s`` (2 ms) has passed since the last send, the recorder pickles what is
queued (one pickle per 64 records) and writes it, without waiting, into the pipe of a writer process
(``service/recording/writer.py``): from the loop's own thread, as far as the pipe takes it
(what it does not take waits for the next call). The writer turns the records into JSON
(schemas.py), decodes the CAN frames with the DBC into ``/decoded/<MESSAGE>``, writes them
with the ``mcap`` writer (chunked, LZ4) and calls ``Writer.flush()`` at least every
``flush_interval_s`` (0.25 s). So the JSON, decoding and compression work does not compete
with the control loop for the interpreter lock (measured: as a thread in the same process
it pushed the loop's p99 latency to 2.8 ms). In simulated time (``lossless``) the writer
starts (imports, opens the file) while the loop runs; a live loop waits for it in the
constructor. A path that cannot be written fails in the constructor. If the writer
dies, the loop goes on and the records are counted as dropped. If the service process
dies, the writer sees the pipe close and finishes the file; if both die (SIGKILL of the
group, power loss), everything up to the last flush is on disk and reader.py recovers
it. :meth:`close` sends what is left and waits for the writer to finish the file
(summary, index, footer).

With a live address the writer also serves every message it writes over the Foxglove
WebSocket protocol (service/recording/live.py), or only serves them (no path): nothing of
it runs in the service's process.

Log time of every message: the runtime's injected clock in integer nanoseconds (the
simulator's clock in the lockstep demo, ``time.monotonic`` in ``ehfdi service``).
"""

import collections
import contextlib
import dataclasses
import logging
import os
import pickle
import select
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, NamedTuple

from dbc.frame import ReceivedFrame
from service.recording.records import (
    ActiveTestRecord,
    EventRecord,
    FrameRecord,
    Record,
    SampleRecord,
    TickBatch,
    WindowRecord,
)
from service.recording.snapshot import take
from service.recording.writer import READY, frame_bytes, recv_frame

if TYPE_CHECKING:
    from collections.abc import Sequence

    from service.active_tests.report import TestReport
    from service.node import ServiceNode
    from service.recording.live import LiveAddress

log = logging.getLogger(__name__)

CLOSE_WAIT_S = 60.0
"""How long a blocking send (the close, a full lossless queue) waits for a writer that
takes nothing, and the close for the writer's answers, before it gives the writer up."""
START_WAIT_S = 600.0
"""How long a live recorder waits for its writer's "ready": a fresh interpreter's imports,
about a CPU second here, but measured at over 60 s in the emulated CI VM beside the
valves' process (a start-up only: nothing is cycled yet)."""


class _WriterPipe(NamedTuple):
    """The writer process and its pipe's ends: ``out`` its stdin (non-blocking, ``fd``),
    ``inp`` its stdout (its answers)."""

    proc: "subprocess.Popen[bytes]"
    out: IO[bytes]
    inp: IO[bytes]
    fd: int


@dataclass(slots=True)
class _Logged:
    """The last batch-LS window and the last active test's report logged, each by identity
    (the pipeline keeps the same objects until a new one comes)."""

    window: object = None
    report: object = None


@dataclass(slots=True)
class RecorderStats:
    queued: int = 0
    written: int = 0
    dropped: int = 0


class McapRecorder:
    """Writes one MCAP file; see the module docstring."""

    def __init__(self, path: str | Path | None, *, dbc_text: str, metadata: dict[str, str],
                 attachments: list[tuple[str, str, bytes]] | None = None,
                 queue_size: int = 50_000, chunk_size: int = 256 * 1024,
                 flush_interval_s: float = 0.25, batch_interval_s: float = 0.002,
                 batch_items: int = 64, lossless: bool = False,
                 clock: Callable[[], float] = time.monotonic,
                 live: "LiveAddress | None" = None) -> None:
        """``lossless``: when the queue is full, wait for the writer instead of dropping:
        for runs in simulated time (the lockstep demo, ``replay --out``), which have no
        deadline and would otherwise outrun the writer and lose records. Never for the
        real-time service. ``clock``: for ``batch_interval_s`` only. ``live``: the writer
        also serves the log's topics there (service/recording/live.py; ``live_port`` the
        port it listens on); ``path`` None: it only serves them (no file). A live recorder
        waits for its writer in the constructor, lossless or not: an address that cannot
        be served fails here (OSError), before the run."""
        self.path = Path(path) if path is not None else None
        self.queue_size = queue_size
        self.lossless = lossless
        self.batch_interval_s = batch_interval_s
        self.batch_items = batch_items
        self.stats = RecorderStats()
        self._clock = clock
        self._q: collections.deque[Record] = collections.deque()
        self._events: collections.deque[EventRecord | ActiveTestRecord] = collections.deque()
        self._pending = bytearray()  # pickled batches the pipe has not taken yet
        self._last_send_s = clock()
        self._call = 0
        self._ticks: list[tuple[int, float]] = []
        self._tick_t_ns = 0
        self._logged = _Logged()
        self._closed = False
        self._lost: str | None = None  # why the writer is gone, once it is
        self._ready: tuple[int | None] | None = None  # the writer's ready read: (live port,)
        if self.path is not None:
            with open(self.path, "wb"):  # a path that cannot be written fails here, at once
                pass
        # a fresh interpreter (not a fork of this threaded process), same process group:
        # it ignores SIGINT (the service decides when to stop) but dies with the group
        proc = subprocess.Popen([sys.executable, "-m", "service.recording.writer"],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        assert proc.stdin is not None and proc.stdout is not None
        self._writer = _WriterPipe(proc, proc.stdin, proc.stdout, proc.stdin.fileno())
        os.set_blocking(self._writer.fd, False)
        # in simulated time (lossless) the writer starts (imports, opens the file) while the
        # loop runs: what the pipe does not take yet waits in _pending; its "ready" is read
        # at the close (or when it is found gone)
        self._pending += frame_bytes((str(self.path) if self.path is not None else None,
                                      dbc_text, metadata, attachments or [], chunk_size,
                                      flush_interval_s, live))
        self._pending_records = 0  # records in _pending, not all of them in the pipe yet
        self._write(block=False)
        if not lossless or live is not None:
            self._wait_ready()

    def _wait_ready(self) -> None:
        """Wait for the writer's start-up (its imports take about a CPU second). A live loop
        must not share its first second with it: measured, two valves' writers starting
        beside a loaded service's loop starved it of its heartbeat for over 200 ms (both
        valves' EMCY 0x8130). Runs in simulated time (``lossless``) do not wait."""
        self._write(block=True)
        try:
            self._expect_ready(START_WAIT_S)
        except OSError as exc:
            self._writer.proc.kill()  # (one that never answered would wait on its stdin)
            self._writer.proc.wait()
            raise OSError(f"MCAP writer {exc}") from None

    @property
    def writer_pid(self) -> int:
        return self._writer.proc.pid

    # --- hot path ------------------------------------------------------------------------
    def _put(self, item: Record) -> None:
        q = self._q
        if len(q) >= self.queue_size:
            self._send(block=self.lossless)  # the writer is behind: wait (lossless) or drop
            if len(q) >= self.queue_size:
                self.stats.dropped += 1
                return
        q.append(item)
        self.stats.queued += 1

    def _next_call(self) -> int:
        self._call += 1
        return self._call

    def rx(self, frame: ReceivedFrame) -> None:
        """A frame received and handed to the node (one ``handle`` call at clock
        ``frame.t_s``)."""
        t_s, arbitration_id, data, extended, remote, error = frame
        self._put(FrameRecord(False, int(t_s * 1e9), self._next_call(), arbitration_id, data,
                              extended, remote, error, t_s))

    def tx(self, t_s: float, arbitration_id: int, data: bytes) -> None:
        """A frame the node produced (sent, or attempted: send errors are the runtime's)."""
        self._put(FrameRecord(True, int(t_s * 1e9), self._call, arbitration_id, data, False, False, False,
                   t_s))

    def tick(self, t_s: float, node: "ServiceNode") -> None:
        """One ``tick`` call of the node at clock ``t_s`` (batched: one message per 100)."""
        t_ns = int(t_s * 1e9)
        self._ticks.append((self._next_call(), t_s))
        if len(self._ticks) >= 100:
            self._put(TickBatch(self._tick_t_ns, self._ticks))
            self._ticks = []
        if len(self._ticks) == 1:
            self._tick_t_ns = t_ns
        if node.events:
            self._log_events(t_ns, node)

    def flush(self) -> None:
        """Send what is due: ``batch_items`` records waiting, or ``batch_interval_s`` passed
        since the last send. The driver calls it after a tick's frames went out (in the
        live loop the command has gone out before the tick), so the pickling and the pipe
        write never delay a frame."""
        if len(self._q) >= self.batch_items or ((self._q or self._events or self._pending) and
                                                self._clock() - self._last_send_s >=
                                                self.batch_interval_s):
            self._send(block=False)

    def sample(self, t_s: float, node: "ServiceNode") -> None:
        """After a sensor frame was stepped: internals, batch-LS window, events."""
        t_ns = int(t_s * 1e9)
        if node.last_result is None or node.pipeline.last_reference is None:
            return
        self._put(SampleRecord(t_ns, take(node)))
        mon = node.pipeline.monitor
        if mon is not None and mon.window is not None and mon.window is not self._logged.window:
            self._logged.window = mon.window
            e = mon.est  # mutable: a copy for the writer
            self._put(WindowRecord(t_ns, mon.window,
                       dataclasses.replace(e, leak=dict(e.leak), leak_sd=dict(e.leak_sd))))
        if node.events:
            self._log_events(t_ns, node)
        reports = node.pipeline.test_reports
        if reports and reports[-1] is not self._logged.report:
            self._log_reports(t_ns, node.t_s, reports)

    def _log_events(self, t_ns: int, node: "ServiceNode") -> None:
        res = node.last_result
        test = res.test_state.name if res is not None else "NONE"
        for ev in node.events:
            self._events.append(EventRecord(t_ns, node.t_s, str(ev.kind), ev.detail, ev.value,
                                            test))

    def _log_reports(self, t_ns: int, t_s: float, reports: "Sequence[TestReport]") -> None:
        """The reports after the last one logged (all of them if it is gone from the list:
        a list that keeps only the latest)."""
        new = []
        for report in reversed(reports):
            if report is self._logged.report:
                break
            new.append(report)
        self._logged.report = reports[-1]
        for report in reversed(new):
            self._events.append(ActiveTestRecord(t_ns, t_s, report.as_dict()))

    def event(self, t_s: float, service_t_s: float, kind: str, detail: str = "",
              value: float | None = None) -> None:
        """An event from outside the node (start, stop) at clock ``t_s``."""
        self._events.append(EventRecord(int(t_s * 1e9), service_t_s, kind, detail, value))

    # --- sending: in the caller's thread, never blocking it unless asked ---------------
    def _send(self, *, block: bool) -> None:
        """Move what is queued into the writer's pipe, in batches of at most
        ``batch_items`` records (one pickle each), as far as the pipe takes them without
        waiting; ``block``: all of it, waiting for the writer (at most ``CLOSE_WAIT_S``).

        From the loop's own thread, not a thread of its own: such a thread has to win the
        interpreter lock back from the busy loop after every pipe write (up to the 5 ms
        switch interval), so it moved one batch per about 5 ms and fell behind a lockstep
        run (measured: the writer idle 70 % of the time, 50 000 records queued at the
        end, the loop then waiting for them)."""
        q, ev = self._q, self._events
        if self._lost is not None:
            self._drop_all()
            return
        try:
            while True:
                if self._pending and not self._write(block):
                    return  # the pipe is full: the rest goes on a later call
                self._pending_records = 0
                if not q and not ev:
                    break
                items = [q.popleft() for _ in range(min(len(q), self.batch_items))]
                events = [ev.popleft() for _ in range(len(ev))]
                s = self.stats
                try:
                    data = frame_bytes((items, events, (s.queued, s.dropped, len(q))))
                except Exception as exc:  # a record that does not pickle: never the loop's end
                    s.queued -= len(items)
                    s.dropped += len(items)
                    log.error("recorder: %d records not picklable, dropped: %r", len(items), exc)
                    continue
                self._pending += data
                self._pending_records += len(items)
        except OSError as exc:  # the writer is gone: the loop goes on without a log
            self._lost = self._writer_says() or str(exc)
            log.error("MCAP writer lost: %s", self._lost)
            self._drop_all()
        self._last_send_s = self._clock()

    def _drop_all(self) -> None:
        """The writer is gone: what is queued or not yet in the pipe counts as dropped."""
        n = len(self._q) + self._pending_records
        self.stats.queued -= n
        self.stats.dropped += n
        self._q.clear()
        self._events.clear()
        self._pending.clear()
        self._pending_records = 0

    def _write(self, block: bool) -> bool:
        """Write ``_pending`` into the pipe; True when all of it went. ``block``: wait for
        room, but not past ``CLOSE_WAIT_S`` without progress (OSError: a writer that
        stopped reading)."""
        view = memoryview(self._pending)
        done = 0
        since = time.monotonic()
        try:
            while done < len(view):
                try:
                    done += os.write(self._writer.fd, view[done:])
                    since = time.monotonic()
                except BlockingIOError:
                    if not block:
                        break
                    if self._writer.proc.poll() is not None:
                        raise OSError(f"writer exited with status {self._writer.proc.returncode}") from None
                    if time.monotonic() - since > CLOSE_WAIT_S:
                        raise OSError(f"writer took nothing for {CLOSE_WAIT_S:g} s") from None
                    select.select([], [self._writer.fd], [], 0.05)
        finally:
            view.release()
            del self._pending[:done]
        return not self._pending

    def _writer_says(self) -> str | None:
        """The reason a writer that could not start gave (its first answer), if any."""
        if self._ready is not None or not select.select([self._writer.inp], [], [], 0.2)[0]:
            return None
        try:
            answer = recv_frame(self._writer.inp)
        except (EOFError, OSError, pickle.UnpicklingError):
            return None
        return None if self._is_ready(answer) else f"could not start: {answer}"

    def _is_ready(self, answer: object) -> bool:
        """Whether ``answer`` is the writer's ready (it carries the live view's port)."""
        if isinstance(answer, tuple) and len(answer) == 2 and answer[0] == READY:
            self._ready = (answer[1],)
            return True
        return False

    @property
    def live_port(self) -> int | None:
        """The port the live view listens on (None: none, or the writer not ready yet)."""
        return self._ready[0] if self._ready is not None else None

    def _answer(self, wait_s: float = CLOSE_WAIT_S) -> Any:
        """The writer's next answer on its stdout, waited for at most ``wait_s``."""
        if not select.select([self._writer.inp], [], [], wait_s)[0]:
            raise OSError(f"no answer within {wait_s:g} s")
        return recv_frame(self._writer.inp)

    def _expect_ready(self, wait_s: float = CLOSE_WAIT_S) -> None:
        """Read the writer's "ready" unless read already; OSError with its reason if not."""
        if self._ready is None:
            answer = self._answer(wait_s)
            if not self._is_ready(answer):
                raise OSError(f"could not start: {answer}")

    def close(self) -> RecorderStats:
        """Write everything still queued and finish the file (idempotent)."""
        if self._closed:
            return self.stats
        self._closed = True
        if self._ticks:
            self._q.append(TickBatch(self._tick_t_ns, self._ticks))
            self._ticks = []
        self._send(block=True)
        try:
            if self._lost is not None:
                raise OSError(self._lost)
            self._pending += frame_bytes(None)  # end of stream
            try:
                self._write(block=True)
            except OSError as exc:
                raise OSError(self._writer_says() or str(exc)) from None
            self._writer.out.close()
            self._expect_ready()
            self.stats.written = int(self._answer())
        except (OSError, EOFError, ValueError) as exc:
            log.error("MCAP writer lost before the end: %s", exc)
            with contextlib.suppress(OSError):
                self._writer.out.close()
        try:
            self._writer.proc.wait(timeout=CLOSE_WAIT_S)
        except subprocess.TimeoutExpired:
            log.error("MCAP writer did not finish within %g s: killed", CLOSE_WAIT_S)
            self._writer.proc.kill()
        if self.stats.dropped:
            log.warning("recorder dropped %d records (queue full or writer lost)",
                        self.stats.dropped)
        return self.stats
