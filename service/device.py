"""The service's port to the axis: measurements and the node's state come in, the valve
command goes out, whatever the transport between them.

A device profile implements :class:`DevicePort` with the transport's own checks behind
it (codec, E2E counters, the profile's cycle source): ``service/dbc_device.py``, the
project's own DBC profile (one SENSOR_DATA frame per cycle, answered by one VALVE_CMD),
and ``service/cia408_device.py``, a CANopen CiA 408 valve cycled by the SYNC. The service
node (``service/node.py``) knows only this protocol: it sees :class:`AxisSample` values
and hands back a command. The composition root's profile registry (``ehfdi/profiles/``)
says which port a configured profile gets.
"""

from typing import NamedTuple, Protocol

from dbc.frame import ReceivedFrame
from dbc.messages import RejectCounts

Frame = tuple[int, bytes]
"""(arbitration id, payload) of an 11-bit data frame to send."""


class Measurement(NamedTuple):
    """The three readings of one sample as the pipeline takes them (SI)."""

    position_m: float
    p1_pa: float
    p2_pa: float
    reference_mark: bool = False
    """The rod passed the axis' reference mark during the period before this sample."""


class AxisSample(NamedTuple):
    """One cycle of the axis, as the device delivers it (SI units)."""

    position_m: float
    p1_pa: float
    p2_pa: float
    node_active: bool
    """The valve applies the bus setpoint (its device state is ACTIVE)."""
    periods: int
    """Control periods since the previous sample (1 when none was lost; 0 for the very
    first sample; the gap for the first sample after a restart)."""
    restarted: bool
    """The first sample after the cycle count restarted (the first ever, or after a
    reception timeout): the estimators restart here, whatever ``periods`` says."""
    spool_position: float | None = None
    """The valve's own spool position [-1, 1], when the profile reports it."""
    reference_mark: bool = False
    """The rod passed the reference mark during the period before this sample."""


class DeviceInput(NamedTuple):
    """What one received frame meant to the service."""

    sample: AxisSample | None
    """A new cycle of the axis; None for a frame that carries none (the node's status, a
    rejected frame)."""
    frames_lost: bool = False
    """The transport saw frames of the axis go missing (communication degraded)."""
    supply_pa: float | None = None
    """A reading of the supply pressure at the valve [Pa], when the frame carried one."""
    timing_uncertain: bool = False
    """The sample may be a cycle older than the time it is given: a transport whose frames
    carry no counter (CiA 408 PDOs), after a missed cycle, cannot tell a late answer to the
    missed SYNC from the answer to the current one. The node treats it as a late sample."""
    test_permit: bool | None = None
    """The frame was the machine's MACHINE_STATUS (service/machine_permit.py): whether it
    permits an active standstill test now (False too for such a frame rejected); None for
    any other frame."""


class DevicePort(Protocol):
    """One axis behind one transport profile."""

    @property
    def rejected(self) -> RejectCounts:
        """Frames the profile rejected so far (full counts)."""

    def receive(self, frame: ReceivedFrame) -> DeviceInput | None:
        """One frame from the bus (at its wall time ``frame.t_s``); None when it is not for
        the service at all (another node's traffic)."""

    def command(self, setpoint: float) -> Frame:
        """The valve command in [-1, 1] answering the last sample."""

    def hold(self) -> Frame:
        """A command that centres the spool (holds the axis where it is)."""

    def restart(self) -> None:
        """Reception timed out: the next sample restarts the cycle count."""

    def tick(self, t_wall_s: float) -> list[Frame]:
        """The profile's own periodic frames due at wall time ``t_wall_s`` (a SYNC, the
        master's heartbeat; none in the DBC profile, whose node drives the cycle)."""

    def frame_ids(self) -> frozenset[int]:
        """The ids of this axis's frames (several axes on one bus: the runtime hands each
        axis the frames of its ids)."""

    def shared_ids(self) -> frozenset[int]:
        """The ids every axis of the bus receives (the CiA 408 SYNC; none in the DBC
        profile)."""

    def peer_in_real_time(self) -> bool:
        """Whether the valve sends its samples on a real-time clock of its own, so that a
        sample can arrive late against the service's clock (the DBC node's NODE_STATUS
        says so; a lockstep node waits for the command, a SYNC-cycled valve answers the
        service's own SYNC: never late in that sense)."""
