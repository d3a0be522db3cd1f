"""The recorder's writer process: ``python -m service.recording.writer``.

Reads length-prefixed pickles from stdin (the first one: path or None, DBC text,
metadata, attachments, chunk size, flush interval, live address or None; then batches of
recorder tuples; ``None`` ends the stream) and writes the MCAP file (JSON + JSON Schema,
LZ4 chunks), flushing at least every flush interval; with a live address it also serves
every message over the Foxglove WebSocket protocol (service/recording/live.py), and with
no path it only serves them. On end of stream or when stdin closes (the service died) it
finishes the file and reports the number of messages written on stdout. It ignores
SIGINT: the service decides when to stop (and sends the end of stream).
"""

import contextlib
import json
import os
import pickle
import select
import signal
import struct
import sys
import time
from typing import IO, Any

import orjson

from service.recording import schemas
from service.recording.live import LiveAddress, LivePublisher, schema_name_and_data
from service.recording.records import (
    ActiveTestRecord,
    EventRecord,
    FrameRecord,
    Record,
    SampleRecord,
    TickBatch,
    WindowRecord,
)
from service.recording.snapshot import active_test_record, bls_record, sample_record

_LEN = struct.Struct("<I")
READY = "ready"
"""The writer's first answer, with the live view's port (None: no live view): ``(READY,
port)``; anything else is the reason it could not start."""


def frame_bytes(obj: object) -> bytes:
    """One frame of the stream: the pickle's length (4 bytes, little-endian), the pickle."""
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    return _LEN.pack(len(data)) + data


def send_frame(out: IO[bytes], obj: object) -> None:
    out.write(frame_bytes(obj))
    out.flush()


def _read_exact(inp: IO[bytes], n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        chunk = inp.read(n - len(buf))
        if not chunk:
            raise EOFError("stream closed")
        buf += chunk
    return buf


def recv_frame(inp: IO[bytes]) -> Any:
    (n,) = _LEN.unpack(_read_exact(inp, _LEN.size))
    return pickle.loads(_read_exact(inp, n))


_JSON = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode
_ORJSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY


def encode_json(obj: dict[str, Any]) -> bytes:
    """One message's JSON: orjson (about 15x faster than the json module on the sample
    record, the writer's largest cost per sample), the json module for what orjson does
    not take (a type it does not know). NaN and infinities never reach here: the records
    replace them (snapshot.num/fnum); orjson would write null, the json module raises."""
    try:
        return orjson.dumps(obj, option=_ORJSON_OPTIONS)
    except TypeError:
        return _JSON(obj).encode()


class _McapFile:
    """The MCAP file: chunked, LZ4, every topic with its JSON Schema."""

    def __init__(self, path: str, metadata: dict[str, str],
                 attachments: list[tuple[str, str, bytes]], chunk_size: int) -> None:
        from mcap.writer import CompressionType, Writer

        self.file = open(path, "wb")  # noqa: SIM115 (closed in finish())
        self.w = Writer(self.file, chunk_size=chunk_size, compression=CompressionType.LZ4)
        self.w.start(profile=schemas.PROFILE, library="ehfdi")
        self.metadata, self.attachments = metadata, attachments
        self.channels: dict[str, int] = {}

    def started(self) -> None:
        """After the fixed topics: the metadata and attachments, flushed."""
        self.w.add_metadata("ehfdi", self.metadata)
        for name, media_type, data in self.attachments:
            self.w.add_attachment(time.time_ns(), 0, name, media_type, data)
        self.flush()

    def channel(self, topic: str, schema: schemas.JsonSchema) -> None:
        name, data = schema_name_and_data(topic, schema)
        sid = self.w.register_schema(name, "jsonschema", data)
        self.channels[topic] = self.w.register_channel(topic, "json", sid)

    def write(self, topic: str, t_ns: int, data: bytes, seq: int) -> None:
        self.w.add_message(self.channels[topic], log_time=t_ns, publish_time=t_ns,
                           sequence=seq & 0xFFFFFFFF, data=data)

    def flush(self) -> None:
        self.w.flush()  # type: ignore[no-untyped-call]

    def finish(self) -> None:
        self.w.finish()  # type: ignore[no-untyped-call]
        self.file.close()


class _Writer:
    """The records' messages into the MCAP file (``path``; None: no file) and to the live
    view (``live``; None: none)."""

    def __init__(self, path: str | None, dbc_text: str, metadata: dict[str, str],
                 attachments: list[tuple[str, str, bytes]], chunk_size: int,
                 live: LiveAddress | None = None) -> None:
        import cantools

        self.db = cantools.database.load_string(dbc_text, "dbc", strict=True)
        self.names = {m.frame_id: m.name for m in self.db.messages}  # type: ignore[union-attr]
        # the server first: an address that cannot be served fails before the file is made
        self.live = LivePublisher(live) if live is not None else None
        self.file = _McapFile(path, metadata, attachments, chunk_size) if path is not None else None
        self.channels: set[str] = set()
        for topic, schema in schemas.FIXED_TOPICS.items():
            self.channel(topic, schema)
        if self.file is not None:
            self.file.started()
        self.written = 0
        self.last_t_ns = 0

    def channel(self, topic: str, schema: schemas.JsonSchema) -> None:
        self.channels.add(topic)
        if self.file is not None:
            self.file.channel(topic, schema)
        if self.live is not None:
            self.live.channel(topic, schema)

    def write(self, topic: str, t_ns: int, obj: dict[str, Any], seq: int = 0) -> None:
        data = encode_json(obj)
        if self.file is not None:
            self.file.write(topic, t_ns, data, seq)
        if self.live is not None:
            self.live.put(topic, t_ns, data)
        self.written += 1

    def flush(self) -> None:
        if self.file is not None:
            self.file.flush()

    def decoded(self, t_ns: int, arbitration_id: int, data: bytes, seq: int) -> None:
        name = self.names.get(arbitration_id)
        if name is None:
            return
        try:
            sig = self.db.decode_message(arbitration_id, data, decode_choices=False)  # type: ignore[union-attr]
        except Exception:  # a frame that does not decode: only its raw record is kept
            return
        topic = schemas.DECODED_PREFIX + name
        if topic not in self.channels:
            self.channel(topic, schemas.decoded_schema(self.db, name))  # type: ignore[arg-type]
        assert isinstance(sig, dict)
        self.write(topic, t_ns, {k: float(v) for k, v in sig.items()}, seq)  # type: ignore[arg-type]

    def item(self, item: Record) -> None:
        t_ns = item.t_ns
        self.last_t_ns = max(self.last_t_ns, t_ns)
        cls = item.__class__
        if cls is FrameRecord:
            f: FrameRecord = item  # type: ignore[assignment]
            frame = schemas.can_frame(t_ns, f.clock_s, f.arbitration_id, f.extended, f.remote,
                                      f.error, f.data, f.call)
            self.write(schemas.TOPIC_TX if f.sent else schemas.TOPIC_RX, t_ns, frame, f.call)
            if not (f.extended or f.remote or f.error):
                self.decoded(t_ns, f.arbitration_id, f.data, f.call)
        elif cls is TickBatch:
            ticks: list[tuple[int, float]] = item.ticks  # type: ignore[union-attr]
            calls = [c for c, _ in ticks]
            self.write(schemas.TOPIC_TICK, t_ns, {"calls": calls, "clock_s": [t for _, t in ticks]},
                       calls[0])
        elif cls is SampleRecord:
            self.write(schemas.TOPIC_SAMPLE, t_ns, sample_record(item.snapshot))  # type: ignore[union-attr]
        elif cls is WindowRecord:
            w: WindowRecord = item  # type: ignore[assignment]
            self.write(schemas.TOPIC_BLS, t_ns, bls_record(w.window, w.estimates))

    def event(self, ev: EventRecord | ActiveTestRecord) -> None:
        if isinstance(ev, ActiveTestRecord):
            topic = schemas.TOPIC_ACTIVE_TEST
            if topic not in self.channels:
                self.channel(topic, schemas.LATER_TOPICS[topic])
            self.write(topic, ev.t_ns, active_test_record(ev.t_s, ev.report))
            return
        e = ev
        self.write(schemas.TOPIC_EVENTS, e.t_ns, {"t_s": float(e.t_s), "kind": e.kind,
                                                  "detail": str(e.detail), "value": e.value,
                                                  "test_state": e.test_state})

    def stats(self, queued: int, dropped: int, depth: int) -> None:
        self.write(schemas.TOPIC_RECORDER, self.last_t_ns, {
            "queued": queued, "written": self.written, "dropped": dropped, "queue_depth": depth})

    def finish(self) -> None:
        """The file finished first (summary, index, footer), then the live view stopped."""
        if self.file is not None:
            self.file.finish()
        if self.live is not None:
            stats = self.live.close()
            if stats.dropped:
                print(f"live view: {stats.published} messages published, {stats.dropped} "
                      f"dropped (queue full)", file=sys.stderr, flush=True)


def _drop_inherited_priority() -> None:
    """A service in the real-time mode (SCHED_FIFO) passes its policy on to this process;
    the writer must not compete with the loop: back to normal scheduling (lowering is
    always permitted). Its memory is not locked: locks are not inherited."""
    if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _drop_inherited_priority()
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    path, dbc_text, metadata, attachments, chunk_size, flush_interval_s, live = recv_frame(inp)
    try:
        w = _Writer(path, dbc_text, metadata, attachments, chunk_size, live)
    except OSError as exc:  # the file or the live view's address: its own message
        send_frame(out, str(exc))
        return 1
    except Exception as exc:
        send_frame(out, f"{type(exc).__name__}: {exc}")
        return 1
    send_frame(out, (READY, w.live.port if w.live is not None else None))
    next_flush = time.monotonic() + flush_interval_s
    stats = (0, 0, 0)
    try:
        while True:
            ready, _, _ = select.select([inp], [], [], flush_interval_s)
            if ready:
                frame = recv_frame(inp)
                if frame is None:
                    break
                items, events, stats = frame
                for it in items:
                    w.item(it)
                for ev in events:
                    w.event(ev)
                if w.live is not None:
                    w.live.wake()
            now = time.monotonic()
            if now >= next_flush:
                w.stats(*stats)
                w.flush()
                next_flush = now + flush_interval_s
    except (EOFError, OSError):
        pass  # the service process is gone: finish what we have
    w.stats(*stats)
    w.finish()
    with contextlib.suppress(OSError):
        send_frame(out, w.written)
    return 0


if __name__ == "__main__":
    sys.exit(main())
