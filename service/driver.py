"""The one driver loop of the service: a received frame or a tick in, at a time the caller
gives; the node's frames out through an injected ``send``; everything to the recorder.

Used by the live runtime (``service/runtime.py``: python-can receive, the wall clock),
replay (``service/recording/replay.py``: the logged frames and clock values), the
frame-by-frame loop of the composition root (``ehfdi/frame_loop.py``: simulated channels)
and the demo (through the runtime). The node itself is pure (``service/node.py``); the
driver adds only what every caller needs around it, in one place: the order of record,
handle, record the sample, record and send the replies.
"""

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from dbc.frame import ReceivedFrame
from service.device import Frame
from service.node import ServiceNode

if TYPE_CHECKING:
    from service.recording.recorder import McapRecorder

Send = Callable[[Frame], Any]
"""Puts one frame on the bus (what it returns is the caller's)."""


class ServiceDriver:
    """Drives one :class:`ServiceNode`; ``recorder``: log every call (or None)."""

    def __init__(self, node: ServiceNode, send: Send,
                 recorder: "McapRecorder | None" = None) -> None:
        self.node = node
        self.send = send
        self.recorder = recorder

    def receive(self, frame: ReceivedFrame) -> list[Frame]:
        """One received frame (at clock ``frame.t_s``); returns (and sends) the node's
        replies."""
        node, rec = self.node, self.recorder
        if rec is not None:
            rec.rx(frame)
        samples = node.samples
        replies = node.handle(frame)
        if rec is not None and node.samples != samples:
            rec.sample(frame.t_s, node)
        self._out(frame.t_s, replies)
        return replies

    def tick(self, t_s: float) -> list[Frame]:
        """The node's supervision at clock ``t_s``; returns (and sends) what it produces."""
        frames = self.node.tick(t_s)
        rec = self.recorder
        if rec is not None:
            rec.tick(t_s, self.node)
        self._out(t_s, frames)
        if rec is not None:
            rec.flush()  # after the frames: the recorder's sending never delays one
        return frames

    def stop(self, t_s: float) -> list[Frame]:
        """The shutdown frames (HOLD command, SERVICE_STATUS STOPPING), sent."""
        frames = self.node.final_frames()
        self._out(t_s, frames)
        return frames

    def _out(self, t_s: float, frames: list[Frame]) -> None:
        rec, send = self.recorder, self.send
        for frame in frames:
            if rec is not None:
                rec.tx(t_s, *frame)
            send(frame)
