"""Read an ehfdi MCAP log, also one cut short (SIGKILL, full disk, a copy in progress).

The file is read sequentially with ``mcap``'s StreamReader (CRCs validated), so a log
without its summary and footer still yields every complete chunk; reading stops at the
first record that is cut off or fails its CRC, and :class:`Recovery` says how much of
the file that was.

Chunks are taken whole from the StreamReader and opened here (decompressed, their CRC
checked): the records inside are walked by their length prefixes and only the messages of
the wanted topics are unpacked and JSON-decoded. ``mcap``'s own chunk reader parses every
record into an object; most of a log is /service/sample and /decoded, which replay does
not need, so this is several times faster (``scripts/bench_replay.py``).
"""

import io
import json
import struct
import zlib
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader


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


class _CountingFile:
    """Wraps the file to know where the last complete record ended."""

    def __init__(self, f: Any) -> None:
        self.f = f
        self.pos = 0

    def read(self, n: int = -1) -> bytes:
        b: bytes = self.f.read(n)
        self.pos += len(b)
        return b

    def readinto(self, b: Any) -> int:
        n: int = self.f.readinto(b)
        self.pos += n
        return n


def _records(f: _CountingFile) -> Iterator[Any]:
    yield from StreamReader(f, validate_crcs=True, emit_chunks=True).records  # type: ignore[arg-type]


def _chunk_data(chunk: Chunk) -> bytes:
    if chunk.compression == "lz4":
        import lz4.frame

        data: bytes = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "zstd":
        import zstandard

        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise McapError(f"unsupported chunk compression {chunk.compression!r}")
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise McapError(f"chunk CRC mismatch at log time {chunk.message_start_time}")
    return data


_RECORD = struct.Struct("<BQ")         # opcode, length
_MESSAGE = struct.Struct("<HIQ")       # channel id, sequence, log time (then publish time)
_MESSAGE_HEADER = 22                   # ... + publish time (u64)


class _Reading:
    """Channels and schemas seen so far, and where the wanted messages go."""

    def __init__(self, log: Log, topics: set[str] | None) -> None:
        self.log = log
        self.topics = topics
        self.schemas: dict[int, dict[str, Any]] = {}
        self.channels: dict[int, Channel] = {}
        self.wanted: dict[int, list[LogMessage]] = {}

    def record(self, rec: Any) -> None:
        log = self.log
        if isinstance(rec, Schema):
            self.schemas[rec.id] = json.loads(rec.data) if rec.data else {}
        elif isinstance(rec, Channel):
            self.channels[rec.id] = rec
            log.schemas[rec.topic] = self.schemas.get(rec.schema_id, {})
            if self.topics is None or rec.topic in self.topics:
                self.wanted[rec.id] = log.topics[rec.topic]
        elif isinstance(rec, Message):
            dest = self.wanted.get(rec.channel_id)
            if dest is not None:
                dest.append(LogMessage(rec.log_time, rec.sequence, json.loads(rec.data)))
        elif isinstance(rec, Chunk):
            self.chunk(_chunk_data(rec))
        elif isinstance(rec, Metadata):
            log.metadata[rec.name] = dict(rec.metadata)
        elif isinstance(rec, Attachment):
            log.attachments[rec.name] = rec.data

    def chunk(self, data: bytes) -> None:
        """Walk the records of one decompressed chunk (spec: opcode u8, length u64, body)."""
        off, end = 0, len(data)
        wanted, loads = self.wanted, json.loads
        view = memoryview(data)
        while off < end:
            opcode, length = _RECORD.unpack_from(data, off)
            body = off + 9
            off = body + length
            if off > end:
                raise McapError("record runs past the end of its chunk")
            if opcode == Opcode.MESSAGE:
                cid, seq, log_time = _MESSAGE.unpack_from(data, body)
                dest = wanted.get(cid)
                if dest is not None:
                    dest.append(LogMessage(log_time, seq,
                                           loads(view[body + _MESSAGE_HEADER:off].tobytes())))
            elif opcode == Opcode.CHANNEL:
                self.record(Channel.read(ReadDataStream(io.BytesIO(data[body:off]))))
            elif opcode == Opcode.SCHEMA:
                self.record(Schema.read(ReadDataStream(io.BytesIO(data[body:off]))))


def read_log(path: str | Path, topics: set[str] | None = None) -> Log:
    """All messages (JSON decoded) of ``topics`` (default: all), metadata and attachments."""
    p = Path(path)
    total = p.stat().st_size
    log = Log(p, Recovery(False, total, 0))
    reading = _Reading(log, topics)
    with p.open("rb") as raw:
        f = _CountingFile(raw)
        good = 0
        try:
            for rec in _records(f):
                reading.record(rec)
                if isinstance(rec, Footer):
                    log.recovery.complete = True
                good = f.pos
        except Exception as exc:  # truncated or corrupt from here on
            log.recovery.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        log.recovery.bytes_read = total if log.recovery.complete else good
    return log
