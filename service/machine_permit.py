"""The machine's permission for the active standstill tests: its controller's MACHINE_STATUS
frame (``dbc/ehfdi.dbc``, every 10 ms, E2E protected), which both device ports receive the
same way (the machine's controller is a node of its own on either profile's bus:
docs/cia408.md, "The machine's permission"), and what the service node keeps of it.

A frame with TestPermit = 1 grants the permission, one with 0 withdraws it, and so does a
frame of that id that is rejected (CRC, length, counter, range): a permission is only as
good as the frame that carries it. The node (``service/node.py``) withdraws it too when no
frame came for ``runtime.test_permit_timeout_s``, and sets ``Pipeline.test_permitted``.
"""

import logging
from dataclasses import dataclass

from dbc.codec import Codec
from dbc.frame import ReceivedFrame
from dbc.messages import MachineStatus, RejectCounts
from dbc.receiver import Receiver
from service.device import DeviceInput

log = logging.getLogger(__name__)

MESSAGE = "MACHINE_STATUS"

_GRANTED = DeviceInput(None, test_permit=True)
_REFUSED = DeviceInput(None, test_permit=False)


class PermitReception:
    """One axis's MACHINE_STATUS as its device port receives it, through ``receiver`` (the
    port's own, whose reject counts the service reports; it must accept MACHINE_STATUS).
    After a silence longer than ``timeout_s`` the frame's counter check starts afresh (any
    counter is plausible after it: ``dbc.e2e.CounterRx``)."""

    def __init__(self, receiver: Receiver, codec: Codec, timeout_s: float) -> None:
        self.frame_id = codec.frame_id(MESSAGE)
        self.receiver = receiver
        self.timeout_s = timeout_s
        self._last_s: float | None = None

    @classmethod
    def of(cls, codec: Codec | None, timeout_s: float,
           max_counter_delta: int) -> "PermitReception | None":
        """A reception with a receiver of its own; None when ``codec``'s DBC has no
        MACHINE_STATUS (no codec, or a log recorded before it existed)."""
        if codec is None or not codec.has_message(MESSAGE):
            return None
        return cls(Receiver(codec, {MESSAGE}, max_counter_delta), codec, timeout_s)

    @property
    def rejected(self) -> RejectCounts:
        return self.receiver.counts

    def receive(self, frame: ReceivedFrame) -> DeviceInput:
        """A frame of MACHINE_STATUS's id: the permission it gives (False when rejected)."""
        t_s = frame.t_s
        if self._last_s is not None and t_s - self._last_s > self.timeout_s:
            self.receiver.reset(MESSAGE)
        got = self.receiver.receive(frame.arbitration_id, frame.data,
                                    is_extended=frame.is_extended, is_remote=frame.is_remote,
                                    is_error=frame.is_error)
        if got.__class__ is MachineStatus:
            self._last_s = t_s
            return _GRANTED if got.test_permit else _REFUSED
        log.debug("service rejected MACHINE_STATUS: %s", getattr(got, "detail", got))
        return _REFUSED


@dataclass(slots=True)
class HeldPermit:
    """The permission as the service node holds it: granted by the last frame, and not
    older than ``timeout_s`` (wall time, the runtime's clock)."""

    timeout_s: float
    granted: bool = False
    last_s: float | None = None
    """When the last MACHINE_STATUS (or rejected frame of its id) came."""

    def frame(self, t_s: float, permit: bool) -> bool:
        """A frame at ``t_s``; returns the permission now."""
        self.last_s = t_s
        if permit != self.granted:
            log.info("the machine %s active tests", "permits" if permit else "withdrew its "
                     "permission for")
        self.granted = permit
        return permit

    def check(self, t_s: float) -> bool:
        """The permission at ``t_s``: withdrawn once no frame came for ``timeout_s``."""
        if self.granted and self.last_s is not None and t_s - self.last_s > self.timeout_s + 1e-9:
            log.info("no MACHINE_STATUS for %.0f ms: the permission for active tests is "
                     "withdrawn", self.timeout_s * 1e3)
            self.granted = False
        return self.granted
