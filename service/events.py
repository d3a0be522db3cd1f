"""The service's decisions and state changes as events, derived once.

The pipeline derives the fault events of every sample (:class:`FaultEvents`: detection,
isolation, cleared, accommodation on/off, safe stop) and returns them in its step result;
the service node adds the communication events (:class:`CommEvents`) of each call. The
bus frames (FAULT_STATUS on change), the MCAP log (``/events``), replay's comparison and
the demo's summary all read them from there.
"""

from enum import StrEnum
from typing import NamedTuple

from dbc.messages import CommFault, IsolatedFault, ServiceState
from service.fdi.decision import FdiStatus


class EventKind(StrEnum):
    """What happened (the strings are the MCAP ``/events`` kinds)."""

    DETECTION = "detection"
    ISOLATION = "isolation"
    CLEARED = "cleared"
    ACCOMMODATION_ON = "accommodation_on"
    ACCOMMODATION_OFF = "accommodation_off"
    SAFE_STOP = "safe_stop"
    OSCILLATION = "oscillation"
    #: an active standstill test's verdict (detail: "KIND OUTCOME FAULT", value: confidence)
    ACTIVE_TEST = "active_test"
    COMM_FAULT = "comm_fault"
    SERVICE_STATE = "service_state"


#: the fault decisions (replay compares these; the others are communication state)
DECISIONS = frozenset({EventKind.DETECTION, EventKind.ISOLATION, EventKind.CLEARED,
                       EventKind.ACCOMMODATION_ON, EventKind.ACCOMMODATION_OFF,
                       EventKind.SAFE_STOP, EventKind.OSCILLATION, EventKind.ACTIVE_TEST})


class ServiceEvent(NamedTuple):
    """One event: its kind, a detail (a class or fault name, a state) and a value (the
    detection time, the identified size, the held position; None when it has none)."""

    kind: EventKind
    detail: str
    value: float | None = None


def _number(x: float) -> float | None:
    """A JSON number, or None for NaN/inf."""
    return x if x == x and abs(x) != float("inf") else None


_NONE = IsolatedFault.NONE
_NO_EVENTS: tuple[ServiceEvent, ...] = ()


class FaultEvents:
    """The fault events of one pipeline: what changed since the previous sample (a few
    comparisons per sample)."""

    def __init__(self) -> None:
        # the enum members themselves are compared (their .name is a slow descriptor)
        self._detection_s: float | None = None
        self._isolated: IsolatedFault | None = None
        self._isolated_name = "NONE"
        self._accommodating: IsolatedFault | None = None
        self._safe_stop = False

    def update(self, fault: FdiStatus | None, accommodating: IsolatedFault | None,
               safe_stop_position_m: float | None) -> tuple[ServiceEvent, ...]:
        """The events of this sample (usually none)."""
        safe = safe_stop_position_m is not None
        if ((fault is None or (fault.detection_time_s == self._detection_s
                               and fault.isolated is self._isolated))
                and accommodating is self._accommodating and safe == self._safe_stop):
            return _NO_EVENTS
        out: list[ServiceEvent] = []
        if fault is not None:
            self._fault(fault, out)
        if accommodating is not self._accommodating:
            before = self._accommodating.name if self._accommodating is not None else "NONE"
            now = accommodating.name if accommodating is not None else "NONE"
            if now != before:
                out.append(ServiceEvent(EventKind.ACCOMMODATION_ON, now) if now != "NONE"
                           else ServiceEvent(EventKind.ACCOMMODATION_OFF, before))
            self._accommodating = accommodating
        if safe != self._safe_stop:
            out.append(ServiceEvent(EventKind.SAFE_STOP, "trajectory stopped, holding",
                                    safe_stop_position_m))
            self._safe_stop = safe
        return tuple(out)

    def _fault(self, fault: FdiStatus, out: list[ServiceEvent]) -> None:
        if fault.detection_time_s != self._detection_s:
            if fault.detection_time_s is not None:
                out.append(ServiceEvent(EventKind.DETECTION, fault.detected_class.name,
                                        fault.detection_time_s))
            elif self._detection_s is not None:
                out.append(ServiceEvent(EventKind.CLEARED, self._isolated_name))
            self._detection_s = fault.detection_time_s
        if fault.isolated is not self._isolated:
            name = fault.isolated.name
            if name != self._isolated_name and fault.isolated is not _NONE:
                out.append(ServiceEvent(EventKind.ISOLATION, name, _number(float(fault.size))))
            self._isolated, self._isolated_name = fault.isolated, name


class CommEvents:
    """The communication events of one service node: its comm fault and state changes."""

    def __init__(self) -> None:
        self._comm: CommFault | None = None
        self._state: ServiceState | None = None

    def update(self, comm_fault: CommFault, state: ServiceState) -> tuple[ServiceEvent, ...]:
        if comm_fault is self._comm and state is self._state:
            return _NO_EVENTS
        out: list[ServiceEvent] = []
        old_comm = self._comm.name if self._comm is not None else "OK"
        old_state = self._state.name if self._state is not None else "INIT"
        if comm_fault.name != old_comm:
            out.append(ServiceEvent(EventKind.COMM_FAULT, comm_fault.name))
        if state.name != old_state:
            out.append(ServiceEvent(EventKind.SERVICE_STATE, state.name))
        self._comm, self._state = comm_fault, state
        return tuple(out)
