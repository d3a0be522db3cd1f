"""Read an ehfdi MCAP log, also one cut short (SIGKILL, full disk, a copy in progress).

The file is read sequentially with ``mcap``'s StreamReader (CRCs validated), so a log
without its summary and footer still yields every complete chunk; reading stops at the
first record that is cut off or fails its CRC, and :class:`Recovery` says how much of
the file that was.
"""

import json
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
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
    yield from StreamReader(f, validate_crcs=True).records  # type: ignore[arg-type]


def read_log(path: str | Path, topics: set[str] | None = None) -> Log:
    """All messages (JSON decoded) of ``topics`` (default: all), metadata and attachments."""
    p = Path(path)
    total = p.stat().st_size
    schemas: dict[int, dict[str, Any]] = {}
    channels: dict[int, Channel] = {}
    log = Log(p, Recovery(False, total, 0))
    with p.open("rb") as raw:
        f = _CountingFile(raw)
        good = 0
        try:
            for rec in _records(f):
                if isinstance(rec, Schema):
                    schemas[rec.id] = json.loads(rec.data) if rec.data else {}
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                    log.schemas[rec.topic] = schemas.get(rec.schema_id, {})
                elif isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is not None and (topics is None or ch.topic in topics):
                        log.topics[ch.topic].append(
                            LogMessage(rec.log_time, rec.sequence, json.loads(rec.data)))
                elif isinstance(rec, Metadata):
                    log.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Attachment):
                    log.attachments[rec.name] = rec.data
                elif isinstance(rec, Footer):
                    log.recovery.complete = True
                good = f.pos
        except Exception as exc:  # truncated or corrupt from here on
            log.recovery.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        log.recovery.bytes_read = total if log.recovery.complete else good
    return log
