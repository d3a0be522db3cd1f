"""python-can interoperability: MCAP as a python-can log format, and log export.

Registered as python-can plugins (pyproject entry points ``can.io.message_writer`` and
``can.io.message_reader``, key ``.mcap``), so ``python -m can.logger -f run.mcap`` records
a bus to MCAP and ``python -m can.player run.mcap`` (or ``can.LogReader``) plays an MCAP
log, ours included, back onto a bus.

- :class:`McapWriter` writes every frame to ``/can/frames`` (schema ``ehfdi.CanFrame``).
- :class:`McapReader` yields the frames of ``/can/frames``, ``/can/rx`` and ``/can/tx`` in
  log-time order (``is_rx`` False for ``/can/tx``); a truncated file yields what it holds.
- :func:`export` writes a log's raw frames with any python-can writer (.asc, .blf, .log, ...).
"""

import json
from collections.abc import Generator
from pathlib import Path
from typing import Any

import can
from can.io.generic import MessageReader, MessageWriter
from mcap.writer import CompressionType, Writer

from service.recording import schemas
from service.recording.reader import Recovery, read_log

TOPIC_FRAMES = "/can/frames"
_TOPICS = {TOPIC_FRAMES: True, schemas.TOPIC_RX: True, schemas.TOPIC_TX: False}


class McapWriter(MessageWriter):
    """python-can writer for ``.mcap`` files (raw frames, JSON with schema)."""

    def __init__(self, file: Any, **kwargs: Any) -> None:
        self._file = open(file, "wb") if isinstance(file, str | Path) else file  # noqa: SIM115
        self._w = Writer(self._file, chunk_size=64 * 1024, compression=CompressionType.LZ4)
        self._w.start(profile=schemas.PROFILE, library="ehfdi python-can writer")
        sid = self._w.register_schema("ehfdi.CanFrame", "jsonschema",
                                      json.dumps(schemas.CAN_FRAME).encode())
        self._cid = self._w.register_channel(TOPIC_FRAMES, "json", sid)
        self._seq = 0

    def on_message_received(self, msg: can.Message) -> None:
        t_ns = int(msg.timestamp * 1e9)
        self._seq += 1
        self._w.add_message(self._cid, log_time=t_ns, publish_time=t_ns,
                            sequence=self._seq & 0xFFFFFFFF,
                            data=json.dumps(schemas.can_frame(
                                t_ns, float(msg.timestamp), msg.arbitration_id,
                                msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame,
                                bytes(msg.data), 0)).encode())

    def stop(self) -> None:
        self._w.finish()  # type: ignore[no-untyped-call]
        self._file.close()


class McapReader(MessageReader):
    """python-can reader for ``.mcap`` files written by ehfdi or by :class:`McapWriter`."""

    def __init__(self, file: Any, **kwargs: Any) -> None:
        self._path = Path(file) if isinstance(file, str | Path) else Path(file.name)
        self.recovery: Recovery | None = None  # how much of the file was read (after iterating)

    def __iter__(self) -> Generator[can.Message, None, None]:
        log = read_log(self._path, set(_TOPICS))
        self.recovery = log.recovery
        items = [(m.log_time_ns, m.sequence, topic, m.data)
                 for topic in _TOPICS for m in log.messages(topic)]
        items.sort(key=lambda x: (x[0], x[1]))
        for t_ns, _, topic, d in items:
            yield can.Message(timestamp=t_ns / 1e9, arbitration_id=d["id"],
                              is_extended_id=d["extended"], is_remote_frame=d["remote"],
                              is_error_frame=d["error"], dlc=d["dlc"], data=bytes(d["data"]),
                              is_rx=_TOPICS[topic])

    def stop(self) -> None:
        pass


def export(log_path: str | Path, out: str | Path, which: str = "both") -> int:
    """Write the log's raw frames (``rx``, ``tx`` or ``both``) with python-can's writer for
    ``out``'s suffix; returns the number of frames written."""
    keep = {"rx": {True}, "tx": {False}, "both": {True, False}}[which]
    n = 0
    with can.Logger(str(out)) as writer:
        for msg in McapReader(log_path):
            if msg.is_rx in keep:
                writer.on_message_received(msg)
                n += 1
    return n
