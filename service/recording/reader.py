"""Read an ehfdi MCAP log, also one cut short (SIGKILL, full disk, a copy in progress).

The file is walked record by record from the start (the MCAP spec: magic, then records
of opcode u8, length u64, body), so a log without its summary and footer still yields
every complete chunk; reading stops at the first record that is cut off or fails its CRC,
and :class:`Recovery` says how much of the file that was. CRCs are checked: each chunk's
(uncompressed), each attachment's and the data section's.

The walk is done here rather than with ``mcap``'s StreamReader: that parses every record
into an object, the message indexes after each chunk included, and most of a log is
/service/sample and /decoded, which replay does not need. Here a compiled scan finds the
records of the wanted channels inside each decompressed chunk and only those are JSON
decoded (orjson). The rare records (schema, channel, metadata, attachment, footer) are
parsed with ``mcap``'s record classes. ``scripts/bench_replay.py`` times it.
"""

import gc
import io
import mmap
import struct
import zlib
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Footer, Metadata, Schema
from numba import njit  # explicit signature: compiled (or loaded from cache) at import

MAGIC = b"\x89MCAP0\r\n"


@dataclass(slots=True)
class Recovery:
    complete: bool             # footer reached: the file was finished properly
    bytes_total: int
    bytes_read: int            # up to the end of the last complete record
    error: str = ""            # why reading stopped early

    @property
    def fraction(self) -> float:
        return 1.0 if self.complete else self.bytes_read / max(self.bytes_total, 1)


@dataclass(slots=True)
class LogMessage:
    log_time_ns: int
    sequence: int
    data: dict[str, Any]


@dataclass
class Log:
    path: Path
    recovery: Recovery
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    schemas: dict[str, dict[str, Any]] = field(default_factory=dict)   # topic -> JSON Schema
    topics: dict[str, list[LogMessage]] = field(default_factory=lambda: defaultdict(list))

    def messages(self, topic: str) -> list[LogMessage]:
        return self.topics.get(topic, [])

    @property
    def span_s(self) -> float:
        times = [m[0].log_time_ns for m in self.topics.values() if m]
        ends = [m[-1].log_time_ns for m in self.topics.values() if m]
        return (max(ends) - min(times)) / 1e9 if times else 0.0


_RECORD = struct.Struct("<BQ")          # opcode, length
_RELEASE_BYTES = 8 << 20                # the file's pages are handed back in steps of this
_CHUNK = struct.Struct("<QQQII")        # start, end, uncompressed size and CRC, len(compression)
_MESSAGE_HEADER = 22                    # channel id u16, sequence u32, log and publish time u64
_SCHEMA, _CHANNEL, _MESSAGE = int(Opcode.SCHEMA), int(Opcode.CHANNEL), int(Opcode.MESSAGE)
#: columns of :func:`_scan`'s output rows
_OP, _BODY, _END, _CID, _SEQ, _TIME = range(6)


@njit(cache=True)
def _u(buf: np.ndarray, p: int, n: int) -> int:
    v = 0
    for i in range(n):
        v |= int(buf[p + i]) << (8 * i)
    return v


@njit("UniTuple(i8, 2)(Array(u1, 1, 'C', readonly=True), i8, b1[::1], i8[:, ::1])", cache=True)
def _scan(buf: np.ndarray, off: int, wanted: np.ndarray, out: np.ndarray) -> tuple[int, int]:
    """The records of one decompressed chunk from ``off`` on that matter: messages of
    ``wanted`` channel ids, schemas and channels, as rows (opcode, body start, end, channel
    id, sequence, log time) of ``out``. Returns (rows, where to go on): it stops after a
    schema or channel (a new channel may be wanted), and with rows = -1 at a record that
    runs past the end."""
    end, n = buf.size, 0
    while off < end:
        if off + 9 > end:
            return -1, off
        op = int(buf[off])
        body = off + 9
        stop = body + _u(buf, off + 1, 8)
        if stop > end or stop < body:
            return -1, off
        if op == _MESSAGE and stop - body >= _MESSAGE_HEADER:
            cid = _u(buf, body, 2)
            if wanted[cid]:
                row = out[n]
                row[0], row[1], row[2], row[3] = op, body, stop, cid
                row[4], row[5] = _u(buf, body + 2, 4), _u(buf, body + 6, 8)
                n += 1
        elif op in (_SCHEMA, _CHANNEL):
            row = out[n]
            row[0], row[1], row[2] = op, body, stop
            return n + 1, stop
        off = stop
    return n, off


def _decompress(compression: str, data: bytes | memoryview, size: int) -> bytes:
    if compression == "lz4":
        import lz4.frame

        out: bytes = lz4.frame.decompress(data)
    elif compression == "zstd":
        import zstandard

        out = zstandard.decompress(data, size)
    elif compression == "":
        out = bytes(data)
    else:
        raise McapError(f"unsupported chunk compression {compression!r}")
    return out


def _parse(cls: Any, body: bytes | memoryview) -> Any:
    return cls.read(ReadDataStream(io.BytesIO(body)))


class _Reading:
    """Channels and schemas seen so far, and where the wanted messages go."""

    def __init__(self, log: Log, topics: set[str] | None) -> None:
        self.log = log
        self.topics = topics
        self.schemas: dict[int, dict[str, Any]] = {}
        self.wanted = np.zeros(1 << 16, dtype=np.bool_)
        self.dest: dict[int, str] = {}      # channel id -> topic, of the wanted channels
        self.out: list[tuple[str, LogMessage]] = []   # the messages of the current record
        self.rows = np.zeros((0, 6), dtype=np.int64)

    def record(self, op: int, mv: mmap.mmap, body: int, end: int) -> None:
        """One top-level record (``mv[body:end]`` its body)."""
        if op == Opcode.CHUNK:
            self.chunk(mv, body, end)
        elif op == Opcode.MESSAGE:
            cid, seq, t = struct.unpack_from("<HIQ", mv, body)
            topic = self.dest.get(cid)
            if topic is not None:
                self.out.append((topic, LogMessage(t, seq,
                                                   orjson.loads(mv[body + _MESSAGE_HEADER:end]))))
        elif op == Opcode.SCHEMA or op == Opcode.CHANNEL:
            self.definition(op, mv[body:end])
        elif op == Opcode.METADATA:
            rec = _parse(Metadata, mv[body:end])
            self.log.metadata[rec.name] = dict(rec.metadata)
        elif op == Opcode.ATTACHMENT:
            crc = struct.unpack_from("<I", mv, end - 4)[0]
            if crc != 0 and zlib.crc32(mv[body:end - 4]) != crc:
                raise McapError("attachment CRC mismatch")
            rec = _parse(Attachment, mv[body:end])
            self.log.attachments[rec.name] = rec.data

    def definition(self, op: int, body: bytes | memoryview) -> None:
        if op == Opcode.SCHEMA:
            s = _parse(Schema, body)
            self.schemas[s.id] = orjson.loads(s.data) if s.data else {}
            return
        c = _parse(Channel, body)
        self.log.schemas[c.topic] = self.schemas.get(c.schema_id, {})
        if self.topics is None or c.topic in self.topics:
            self.dest[c.id] = c.topic
            self.wanted[c.id] = True

    def chunk(self, mv: mmap.mmap, body: int, end: int) -> None:
        t0, _t1, size, crc, clen = _CHUNK.unpack_from(mv, body)
        p = body + _CHUNK.size
        compression = bytes(mv[p:p + clen]).decode()
        (rlen,) = struct.unpack_from("<Q", mv, p + clen)
        p += clen + 8
        if p + rlen > end:
            raise McapError("chunk records run past the end of the chunk")
        data = _decompress(compression, mv[p:p + rlen], size)
        if crc != 0 and zlib.crc32(data) != crc:
            raise McapError(f"chunk CRC mismatch at log time {t0}")
        if self.rows.shape[0] < len(data) // 9 + 1:
            self.rows = np.zeros((len(data) // 9 + 1, 6), dtype=np.int64)
        buf = np.frombuffer(data, dtype=np.uint8)
        view, dest, loads, out = memoryview(data), self.dest, orjson.loads, self.out.append
        off = 0
        while off < len(data):
            n, off = _scan(buf, off, self.wanted, self.rows)
            if n < 0:
                raise McapError("record runs past the end of its chunk")
            for op, b, e, cid, seq, t in self.rows[:n].tolist():
                if op == _MESSAGE:
                    out((dest[cid], LogMessage(t, seq, loads(view[b + _MESSAGE_HEADER:e]))))
                else:  # a schema or channel, before the messages that use it
                    self.definition(op, view[b:e])


def read_log(path: str | Path, topics: set[str] | None = None) -> Log:
    """All messages (JSON decoded) of ``topics`` (default: all), metadata and attachments.

    The garbage collector is paused while reading: the decoded messages are acyclic, and
    its full collections, each a scan of every message read so far, took about a third of
    the reading time."""
    paused = gc.isenabled()
    gc.disable()
    try:
        stream = LogStream(path, topics)
        topics_of = stream.log.topics
        for topic, m in stream:
            topics_of[topic].append(m)
        return stream.log
    finally:
        if paused:
            gc.enable()


class LogStream:
    """The messages of ``topics`` (default: all) in file order, read as they are iterated:
    memory for one chunk, however long the log. :attr:`log` holds the metadata,
    attachments and schemas read so far (an ehfdi log has them before its first message)
    and, once the iteration has ended, the :class:`Recovery`; its ``topics`` stay empty.
    Iterate once."""

    def __init__(self, path: str | Path, topics: set[str] | None = None) -> None:
        p = Path(path)
        self.total = p.stat().st_size
        self.log = Log(p, Recovery(False, self.total, 0))
        self._reading = _Reading(self.log, topics)
        self.position = 0   # bytes read so far (the end of the last complete record)

    def __iter__(self) -> Iterator[tuple[str, LogMessage]]:
        log, reading = self.log, self._reading
        try:
            with log.path.open("rb") as f:
                if self.total < len(MAGIC):
                    raise McapError("shorter than the MCAP magic")
                # slices of the map are copies (no view of it outlives an exception,
                # which would keep the map from closing)
                with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                    for self.position in _walk(mm, reading, log):
                        yield from reading.out
                        reading.out.clear()
        except Exception as exc:  # truncated or corrupt from here on
            log.recovery.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        finally:
            reading.out.clear()  # a record that failed gives nothing
            reading.rows = np.zeros((0, 6), dtype=np.int64)
        if log.recovery.complete:
            self.position = self.total
        log.recovery.bytes_read = self.position


def _walk(mv: mmap.mmap, reading: _Reading, log: Log) -> Iterator[int]:
    """Records from the start until the footer, yielding the end of each complete one (its
    messages in ``reading.out``); raises where the file is cut off or corrupt."""
    total = len(mv)
    if bytes(mv[:len(MAGIC)]) != MAGIC:
        raise McapError("not an MCAP file (bad magic)")
    off = len(MAGIC)
    crc = zlib.crc32(mv[:off])
    released = 0  # the map's pages before this are handed back (they are not read again)
    while True:
        if off - released >= _RELEASE_BYTES:
            keep = off - off % mmap.PAGESIZE
            mv.madvise(mmap.MADV_DONTNEED, released, keep - released)
            released = keep
        if off + 9 > total:
            raise McapError(f"the file ends inside a record header at byte {off}")
        op, length = _RECORD.unpack_from(mv, off)
        body, end = off + 9, off + 9 + int(length)
        if end > total:
            raise McapError(f"record 0x{op:02X} at byte {off} is cut off "
                            f"({total - body} of {length} bytes)")
        if op == Opcode.DATA_END:
            expected = struct.unpack_from("<I", mv, body)[0] if length >= 4 else 0
            if expected != 0 and expected != crc:
                raise McapError("data section CRC mismatch")
        reading.record(op, mv, body, end)
        crc = zlib.crc32(mv[off:end], crc)
        off = end
        if op == Opcode.FOOTER:
            _parse(Footer, mv[body:end])
            log.recovery.complete = True
            yield off
            return
        yield off
