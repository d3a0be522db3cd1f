#!/usr/bin/env python
"""A Foxglove WebSocket client for the live view (docs/live_view.md): connects, reads the
server's advertisements, subscribes to the topics asked for (all by default) and takes
the messages until the time is up or the server closes the connection.

``tests/service/test_live_view.py`` uses :func:`watch` to check what ``ehfdi demo --live``
serves; ``scripts/bench_live.py`` runs this file as a viewer process beside the timed loop
(a process of its own, so that its work never shares the loop's interpreter lock).

Usage: ``python scripts/live_client.py ws://127.0.0.1:8765 [--seconds S] [--topic T ...]``;
prints one JSON object: the messages received per topic.
"""

import argparse
import json
import struct
import time
from collections.abc import Collection
from dataclasses import dataclass, field
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect
from websockets.typing import Subprotocol

SUBPROTOCOLS = [Subprotocol("foxglove.sdk.v1"), Subprotocol("foxglove.websocket.v1")]
"""The SDK's server speaks the Foxglove WebSocket protocol under the name
``foxglove.sdk.v1`` (0.30); older servers under ``foxglove.websocket.v1``."""

MESSAGE_DATA = 0x01
_HEADER = struct.Struct("<BIQ")  # opcode, subscription id, log time [ns]


@dataclass
class Received:
    """What one connection received: the server's info, every channel advertised (by
    id), per topic the messages (log time [ns], payload; ``keep`` False: counts only)."""

    subprotocol: str | None = None
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    closed_by_server: bool = False


def watch(url: str, seconds: float, topics: Collection[str] | None = None,
          keep: bool = True, open_timeout_s: float = 30.0) -> Received:
    """Subscribe to ``topics`` (None: every topic, as advertised, later ones too) and take
    the messages for ``seconds`` or until the server closes the connection."""
    got = Received()
    topic_of: dict[int, str] = {}  # subscription id -> topic
    with connect(url, subprotocols=SUBPROTOCOLS, open_timeout=open_timeout_s,
                 max_size=None) as ws:
        got.subprotocol = ws.subprotocol
        deadline = time.monotonic() + seconds
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                frame = ws.recv(timeout=remaining)
            except TimeoutError:
                break
            except ConnectionClosed:
                got.closed_by_server = True
                break
            if isinstance(frame, str):
                _control(ws, json.loads(frame), got, topics, topic_of)
                continue
            opcode, subscription, t_ns = _HEADER.unpack_from(frame)
            if opcode == MESSAGE_DATA and subscription in topic_of:
                topic = topic_of[subscription]
                got.counts[topic] = got.counts.get(topic, 0) + 1
                if keep:
                    got.messages.setdefault(topic, []).append((t_ns, frame[_HEADER.size:]))
    return got


def _control(ws: Any, msg: dict[str, Any], got: Received, topics: Collection[str] | None,
             topic_of: dict[int, str]) -> None:
    """A JSON message of the server: its info, or channels to subscribe to."""
    if msg.get("op") == "serverInfo":
        got.server_info = msg
    elif msg.get("op") == "advertise":
        subscriptions = []
        for ch in msg["channels"]:
            got.channels[ch["id"]] = ch
            if topics is None or ch["topic"] in topics:
                sub = len(topic_of) + 1
                topic_of[sub] = ch["topic"]
                subscriptions.append({"id": sub, "channelId": ch["id"]})
        if subscriptions:
            ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("url", help="ws://HOST:PORT")
    ap.add_argument("--seconds", type=float, default=10.0, help="how long at most (default 10)")
    ap.add_argument("--topic", action="append", help="a topic to subscribe to (default all)")
    args = ap.parse_args(argv)
    got = watch(args.url, args.seconds, args.topic, keep=False)
    print(json.dumps({"subprotocol": got.subprotocol, "closed_by_server": got.closed_by_server,
                      "advertised": sorted(c["topic"] for c in got.channels.values()),
                      "messages": got.counts, "cpu_s": round(time.process_time(), 3)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
