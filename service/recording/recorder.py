"""The service's MCAP recorder: a bounded queue on the hot path, a writer thread off it.

Hot path (:meth:`McapRecorder.rx`, ``tx``, ``tick``, ``sample``): append a small tuple to
a ``collections.deque`` (atomic under the GIL, no lock, no I/O, no JSON). When the queue
holds ``queue_size`` records the record is dropped and counted instead of blocking the
control loop; events (detection, isolation, accommodation, communication) go to their own
queue and are never dropped.

Writer thread: turns the tuples into JSON (schemas.py), decodes the CAN frames with the
DBC into ``/decoded/<MESSAGE>``, writes them with the ``mcap`` writer (chunked, LZ4) and
calls ``Writer.flush()`` at least every ``flush_interval_s`` (default 0.25 s) so that a
process killed with SIGKILL loses at most that much plus the queue's backlog; the reader
(reader.py) recovers the rest. :meth:`close` drains the queues and finishes the file
(summary, index, footer).

Log time of every message: the runtime's injected clock in integer nanoseconds (the
simulator's clock in the lockstep demo, ``time.monotonic`` in ``ehfdi service``).
"""

import collections
import dataclasses
import json
import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

from mcap.writer import CompressionType, Writer

from service.recording import schemas as S
from service.recording.snapshot import EventTracker, bls_record, sample_record, take

if TYPE_CHECKING:
    from cantools.database import Database

    from service.node import ServiceNode

log = logging.getLogger(__name__)
_DUMPS = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode


@dataclass(slots=True)
class RecorderStats:
    queued: int = 0
    written: int = 0
    dropped: int = 0


class McapRecorder:
    """Writes one MCAP file; see the module docstring."""

    def __init__(self, path: str | Path, db: "Database", *, metadata: dict[str, str],
                 attachments: list[tuple[str, str, bytes]] | None = None,
                 queue_size: int = 50_000, chunk_size: int = 256 * 1024,
                 flush_interval_s: float = 0.25) -> None:
        self.path = Path(path)
        self.db = db
        self.queue_size = queue_size
        self.flush_interval_s = flush_interval_s
        self.stats = RecorderStats()
        self._q: collections.deque[tuple[Any, ...]] = collections.deque()
        self._events: collections.deque[tuple[Any, ...]] = collections.deque()
        self._tracker = EventTracker()
        self._call = 0
        self._ticks: list[tuple[int, float]] = []
        self._tick_t_ns = 0
        self._last_window: object = None
        self._closed = False
        self._stop = threading.Event()
        self._file: BinaryIO = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        self._w = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.LZ4)
        self._w.start(profile=S.PROFILE, library="ehfdi")
        self._channels: dict[str, int] = {}
        for topic, schema in S.FIXED_TOPICS.items():
            self._channel(topic, schema)
        self._names = {m.frame_id: m.name for m in db.messages}
        self._w.add_metadata("ehfdi", metadata)
        for name, media_type, data in attachments or []:
            self._w.add_attachment(time.time_ns(), 0, name, media_type, data)
        self._w.flush()  # type: ignore[no-untyped-call]
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    def _channel(self, topic: str, schema: S.JsonSchema) -> int:
        sid = self._w.register_schema(str(schema.get("title", topic)), "jsonschema",
                                      json.dumps(schema).encode())
        cid = self._w.register_channel(topic, "json", sid)
        self._channels[topic] = cid
        return cid

    # --- hot path ------------------------------------------------------------------------
    def _put(self, item: tuple[Any, ...]) -> None:
        if len(self._q) >= self.queue_size:
            self.stats.dropped += 1
            return
        self._q.append(item)
        self.stats.queued += 1

    def _next_call(self) -> int:
        self._call += 1
        return self._call

    def rx(self, t_s: float, arbitration_id: int, data: bytes, extended: bool = False,
           remote: bool = False, error: bool = False) -> None:
        """A frame received and handed to the node (one ``handle`` call at clock ``t_s``)."""
        self._put(("rx", int(t_s * 1e9), self._next_call(), arbitration_id, data, extended,
                   remote, error, t_s))

    def tx(self, t_s: float, arbitration_id: int, data: bytes) -> None:
        """A frame the node produced (sent, or attempted: send errors are the runtime's)."""
        self._put(("tx", int(t_s * 1e9), self._call, arbitration_id, data, False, False, False,
                   t_s))

    def tick(self, t_s: float, node: "ServiceNode") -> None:
        """One ``tick`` call of the node at clock ``t_s`` (batched: one message per 100)."""
        t_ns = int(t_s * 1e9)
        self._ticks.append((self._next_call(), t_s))
        if len(self._ticks) >= 100:
            self._put(("ticks", self._tick_t_ns, self._ticks))
            self._ticks = []
        if len(self._ticks) == 1:
            self._tick_t_ns = t_ns
        for ev in self._tracker.update_comm(node):
            self._events.append((t_ns, node.t_s, *ev))

    def sample(self, t_s: float, node: "ServiceNode") -> None:
        """After a sensor frame was stepped: internals, batch-LS window, events."""
        t_ns = int(t_s * 1e9)
        if node.last_result is None or node.pipeline.last_reference is None:
            return
        self._put(("sample", t_ns, take(node)))
        mon = node.pipeline.monitor
        if mon is not None and mon.window is not None and mon.window is not self._last_window:
            self._last_window = mon.window
            e = mon.est  # mutable: a copy for the writer thread
            self._put(("bls", t_ns, mon.window,
                       dataclasses.replace(e, leak=dict(e.leak), leak_sd=dict(e.leak_sd))))
        for ev in self._tracker.update(node):
            self._events.append((t_ns, node.t_s, *ev))

    def event(self, t_s: float, service_t_s: float, kind: str, detail: str = "",
              value: float | None = None) -> None:
        """An event from outside the node (start, stop) at clock ``t_s``."""
        self._events.append((int(t_s * 1e9), service_t_s, kind, detail, value))

    # --- writer thread -------------------------------------------------------------------
    def _write(self, topic: str, t_ns: int, obj: dict[str, Any], seq: int = 0) -> None:
        self._w.add_message(self._channels[topic], log_time=t_ns, publish_time=t_ns,
                            sequence=seq & 0xFFFFFFFF, data=_DUMPS(obj).encode())
        self.stats.written += 1

    def _decoded(self, t_ns: int, arbitration_id: int, data: bytes, seq: int) -> None:
        name = self._names.get(arbitration_id)
        if name is None:
            return
        try:
            sig = self.db.decode_message(arbitration_id, data, decode_choices=False)
        except Exception:  # a frame that does not decode: only its raw record is kept
            return
        topic = S.DECODED_PREFIX + name
        if topic not in self._channels:
            self._channel(topic, S.decoded_schema(self.db, name))
        assert isinstance(sig, dict)
        self._write(topic, t_ns, {k: float(v) for k, v in sig.items()}, seq)  # type: ignore[arg-type]

    def _write_one(self, item: tuple[Any, ...]) -> None:
        kind, t_ns = item[0], item[1]
        if kind in ("rx", "tx"):
            _, _, call, fid, data, ext, rem, err, clock_s = item
            frame = {"timestamp_ns": t_ns, "clock_s": clock_s, "id": fid, "extended": ext,
                     "remote": rem, "error": err, "dlc": len(data), "data": list(data),
                     "call": call}
            self._write(S.TOPIC_RX if kind == "rx" else S.TOPIC_TX, t_ns, frame, call)
            if not (ext or rem or err):
                self._decoded(t_ns, fid, data, call)
        elif kind == "ticks":
            calls = [c for c, _ in item[2]]
            self._write(S.TOPIC_TICK, t_ns, {"calls": calls, "clock_s": [t for _, t in item[2]]},
                        calls[0])
        elif kind == "sample":
            self._write(S.TOPIC_SAMPLE, t_ns, sample_record(item[2]))
        elif kind == "bls":
            self._write(S.TOPIC_BLS, t_ns, bls_record(item[2], item[3]))

    def _drain_events(self) -> None:
        while self._events:
            t_ns, t_s, kind, detail, value = self._events.popleft()
            self._write(S.TOPIC_EVENTS, t_ns, {"t_s": float(t_s), "kind": kind,
                                               "detail": str(detail), "value": value})

    def _run(self) -> None:
        next_flush = time.monotonic() + self.flush_interval_s
        last_t_ns = 0
        while True:
            stopping = self._stop.is_set()
            n = 0
            while self._q and n < 2000:
                item = self._q.popleft()
                last_t_ns = item[1]
                self._write_one(item)
                n += 1
            self._drain_events()
            now = time.monotonic()
            if now >= next_flush:
                self._write(S.TOPIC_RECORDER, last_t_ns, {
                    "queued": self.stats.queued, "written": self.stats.written,
                    "dropped": self.stats.dropped, "queue_depth": len(self._q)})
                self._w.flush()  # type: ignore[no-untyped-call]
                next_flush = now + self.flush_interval_s
            if stopping and not self._q and not self._events:
                return
            if n == 0:
                time.sleep(0.005)

    def close(self) -> RecorderStats:
        """Write everything still queued and finish the file (idempotent)."""
        if self._closed:
            return self.stats
        self._closed = True
        if self._ticks:
            self._q.append(("ticks", self._tick_t_ns, self._ticks))
            self._ticks = []
        self._stop.set()
        self._thread.join()
        self._w.finish()  # type: ignore[no-untyped-call]
        self._file.close()
        if self.stats.dropped:
            log.warning("recorder dropped %d records (queue full)", self.stats.dropped)
        return self.stats
