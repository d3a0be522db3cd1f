"""The live view: the log's topics served over the Foxglove WebSocket protocol
(``ehfdi service --live``, ``ehfdi demo --live``; docs/live_view.md).

It runs in the recorder's writer process (service/recording/writer.py), never in the
service's: the writer already turns every record into the JSON of its topic, and each
message it writes into the MCAP file it also hands to :meth:`LivePublisher.put`, an append
to a bounded queue. A publisher thread drains the queue into the ``foxglove-sdk`` server's
channels (the SDK's WebSocket server runs in its own native threads). When the queue holds
:data:`QUEUE_SIZE` messages (no viewer keeps up, or the writer's own work starves the
thread) new ones are dropped and counted: the file is never made to wait for a viewer.

The channels are the log's: one per topic the writer registers, with the same JSON Schema
(the same name and bytes, :func:`schema_name_and_data`), registered when the writer
registers the topic in the file.
"""

import collections
import json
import threading
from dataclasses import dataclass
from typing import Any, NamedTuple

DEFAULT_HOST = "127.0.0.1"

QUEUE_SIZE = 4096
"""Messages waiting for the publisher thread at most. The service produces about 6 000
messages a second in real time (the sample, the frames received and sent and their decoded
signals): 4 096 is about 0.7 s of them, more than the writer's longest pause (a chunk
compressed and written, the interpreter lock held by its main thread) and little enough
that a viewer never lags the service by more than that or holds more than a few MB."""

LINGER_S = 0.2
"""At the end, how long the publisher waits for its queue to empty before the server stops
(the server sends what it has taken before it closes the connections)."""


class LiveAddress(NamedTuple):
    """Where the live view listens: ``port`` 0 asks the system for a free one."""

    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.host}:{self.port}"


def parse_address(text: str) -> LiveAddress:
    """``[HOST:]PORT`` (HOST default 127.0.0.1; ``[::1]:PORT`` for an IPv6 address);
    ValueError with the reason for anything else."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    elif host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if sep and not host:
        raise ValueError(f"{text!r}: no host before the ':' (give [HOST:]PORT)")
    if ":" in host and not text.startswith("["):
        raise ValueError(f"{text!r}: an IPv6 host goes in brackets, [HOST]:PORT")
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise ValueError(f"{text!r}: the port must be a number 0..65535 (give [HOST:]PORT)")
    return LiveAddress(host, int(port_text))


def schema_name_and_data(topic: str, schema: dict[str, Any]) -> tuple[str, bytes]:
    """The schema's name and bytes as the log registers them (the MCAP writer and the live
    channels both use this)."""
    return str(schema.get("title", topic)), json.dumps(schema).encode()


@dataclass(slots=True)
class LiveStats:
    published: int = 0
    dropped: int = 0


class LivePublisher:
    """The WebSocket server, its channels and the publisher thread; see the module
    docstring. Raises OSError (one line) when the server cannot listen at the address."""

    def __init__(self, address: LiveAddress, name: str = "ehfdi") -> None:
        import foxglove

        self._foxglove = foxglove
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(name=name, host=address.host,
                                                 port=address.port, context=self._context)
        except (RuntimeError, ValueError, OverflowError) as exc:
            reason = str(exc).removeprefix("FoxgloveError: ").removeprefix("Failed to bind port: ")
            raise OSError(f"live view cannot serve on {address}: {reason}") from None
        self.port = int(self._server.port)
        self.stats = LiveStats()
        self._channels: dict[str, foxglove.Channel] = {}
        self._queue: collections.deque[tuple[foxglove.Channel, int, bytes]] = collections.deque()
        self._wake = threading.Event()
        self._closing = False
        self._abandon = False
        self._thread = threading.Thread(target=self._publish, name="live-publisher",
                                        daemon=True)
        self._thread.start()

    def channel(self, topic: str, schema: dict[str, Any]) -> None:
        """Advertise ``topic`` with the log's schema for it."""
        name, data = schema_name_and_data(topic, schema)
        fx = self._foxglove
        self._channels[topic] = fx.Channel(
            topic, schema=fx.Schema(name=name, encoding="jsonschema", data=data),
            message_encoding="json", context=self._context)

    def put(self, topic: str, t_ns: int, data: bytes) -> None:
        """Queue one message of a registered topic (dropped and counted when full)."""
        if len(self._queue) >= QUEUE_SIZE:
            self.stats.dropped += 1
            return
        self._queue.append((self._channels[topic], t_ns, data))

    def wake(self) -> None:
        """A batch was queued: the publisher thread has work."""
        self._wake.set()

    def _publish(self) -> None:
        q = self._queue
        while True:
            self._wake.wait(0.05)
            self._wake.clear()
            while q and not self._abandon:
                ch, t_ns, data = q.popleft()
                ch.log(data, log_time=t_ns)
                self.stats.published += 1
            if self._closing and (self._abandon or not q):
                return

    def close(self) -> LiveStats:
        """Publish what is queued (at most :data:`LINGER_S`), then stop the server."""
        self._closing = True
        self._wake.set()
        self._thread.join(LINGER_S)
        self._abandon = True  # what is still queued then is dropped
        self._thread.join()
        self.stats.dropped += len(self._queue)
        self._queue.clear()
        self._server.stop()
        return self.stats
