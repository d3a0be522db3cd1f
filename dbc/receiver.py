"""The receiving side of the contract: stateless decode plus each message's alive-counter
check (AUTOSAR E2E profile 2, ``dbc/e2e.py``) and the reject counters a node reports."""

from collections.abc import Iterable, Mapping
from typing import NamedTuple

from .codec import Buffer, Codec
from .e2e import CounterRx, E2EStatus
from .messages import (
    Decoded,
    RejectCounts,
    Rejected,
    RejectReason,
)


class Reception(NamedTuple):
    """One received frame: what it decoded to, with its alive-counter check, so that a
    receiver's caller never recomputes the counter state."""

    result: Decoded | Rejected
    e2e_status: E2EStatus | None = None
    """The counter check of this frame; None for a frame not E2E protected or rejected
    before its counter was looked at (CRC, length, range, unknown id)."""
    counter_delta: int | None = None
    """(counter - the reference before this frame) mod 16; None without a reference
    (the first frame, after a reset) or when the counter was not checked."""


_UNCHECKED_OTHER = RejectReason.OTHER


class Receiver:
    """Stateless decode plus a per-message alive-counter check and reject counters.

    ``accept``: names of the messages this node consumes. Frames of other messages of
    the DBC are rejected as OTHER ("not accepted"); ids not in the DBC as UNKNOWN_ID.
    Accepted E2E frames whose counter check (:class:`dbc.e2e.CounterRx`) says REPEATED
    or WRONG_SEQUENCE are rejected as COUNTER. :attr:`counts` folds the reasons into
    the wire counters (UNKNOWN_ID and OTHER both into ``other``). Call :meth:`reset`
    for a message when its reception timeout expires.
    """

    def __init__(self, codec: Codec, accept: Iterable[str], max_delta: int = 3) -> None:
        """Receive the messages named in ``accept`` (KeyError for a name not in the DBC)."""
        self._codec = codec
        names = set(accept)
        self._accept = frozenset(codec.frame_id(name) for name in names)
        self._rx = {
            codec.frame_id(name): CounterRx(max_delta) for name in names if codec.is_e2e(name)
        }
        self._status: dict[int, E2EStatus] = {}
        self._counts = dict.fromkeys(RejectReason, 0)
        self._foreign = frozenset(
            m.frame_id for m in codec.database.messages if m.frame_id not in self._accept
        )

    def is_foreign(self, arbitration_id: int, *, is_extended: bool = False,
                   is_error: bool = False) -> bool:
        """True for a data frame of another message of the contract (another node's
        traffic): a caller may skip it without counting it as a rejection."""
        return not (is_error or is_extended) and arbitration_id in self._foreign

    @property
    def counts(self) -> RejectCounts:
        """Rejections so far, folded into the wire counters (full counts)."""
        return RejectCounts.from_reasons(self._counts)

    @property
    def reason_counts(self) -> Mapping[RejectReason, int]:
        """Rejections so far by reason (a copy)."""
        return dict(self._counts)

    def status(self, name: str) -> E2EStatus | None:
        """Counter status of the last CRC- and range-valid frame of ``name`` (None: none yet)."""
        return self._status.get(self._codec.frame_id(name))

    def status_of(self, frame_id: int) -> E2EStatus | None:
        """:meth:`status` by frame id (per frame: no name lookup)."""
        return self._status.get(frame_id)

    def reset(self, name: str | None = None) -> None:
        """Resynchronise the counter check of ``name`` (all messages if None): after a timeout."""
        ids = list(self._rx) if name is None else [self._codec.frame_id(name)]
        for frame_id in ids:
            if frame_id in self._rx:
                self._rx[frame_id].reset()
                self._status.pop(frame_id, None)

    def receive(
        self,
        arbitration_id: int,
        data: Buffer,
        *,
        is_extended: bool = False,
        is_remote: bool = False,
        is_error: bool = False,
    ) -> Decoded | Rejected:
        """Decode, check the counter and count rejections; never raises."""
        return self.receive_checked(arbitration_id, data, is_extended=is_extended,
                                    is_remote=is_remote, is_error=is_error).result

    def receive_checked(
        self,
        arbitration_id: int,
        data: Buffer,
        *,
        is_extended: bool = False,
        is_remote: bool = False,
        is_error: bool = False,
    ) -> Reception:
        """:meth:`receive`, with the frame's counter check and counter delta; never raises."""
        try:
            got = self._receive(arbitration_id, data, is_extended, is_remote, is_error)
        except Exception as exc:  # receive must never raise
            got = Reception(Rejected(_UNCHECKED_OTHER, arbitration_id,
                                     f"{type(exc).__name__}: {exc}"))
        result = got.result
        if result.__class__ is Rejected:
            self._counts[result.reason] += 1
        return got

    def _receive(
        self, arbitration_id: int, data: Buffer, is_extended: bool, is_remote: bool,
        is_error: bool,
    ) -> Reception:
        if arbitration_id not in self._accept and not (is_extended or is_error):
            name = self._codec.message_name(arbitration_id)
            if name is not None:
                return Reception(Rejected(RejectReason.OTHER, arbitration_id,
                                          f"{name} not accepted"))
        result = self._codec.decode(
            arbitration_id, data, is_extended=is_extended, is_remote=is_remote,
            is_error=is_error,
        )
        rx = None if result.__class__ is Rejected else self._rx.get(arbitration_id)
        if rx is None:
            return Reception(result)
        last, counter = rx.last, data[1] & 0x0F
        status = rx.check(counter)
        self._status[arbitration_id] = status
        delta = None if last is None else (counter - last) & 0x0F
        if status.accepted:
            return Reception(result, status, delta)
        name = self._codec.message_name(arbitration_id)
        detail = f"{name}: {status.name} counter {counter} after {last}"
        return Reception(Rejected(RejectReason.COUNTER, arbitration_id, detail), status, delta)
