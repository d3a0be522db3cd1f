"""A frame as received, in one object: what the driver, the service node, the device ports
and the recorder pass along for every received frame (the clock value it was handed over
at, its identifier, its payload, its flags).

A ``NamedTuple``: immutable like a frozen dataclass, and created in about a third of a
frozen dataclass's time (0.16 us against 0.45 us on the CI machine; one per received frame
on the service's hot path)."""

from typing import NamedTuple


class ReceivedFrame(NamedTuple):
    """One received CAN frame at clock ``t_s``."""

    t_s: float
    """The clock value the frame was handed to the service at [s] (the wall clock live,
    the simulator's time in lockstep, the logged value in replay)."""
    arbitration_id: int
    data: bytes
    is_extended: bool = False
    is_remote: bool = False
    is_error: bool = False
