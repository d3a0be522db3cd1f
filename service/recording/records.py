"""The records the recorder hands to its writer process (pickled in batches): one typed
record per kind, so the writer dispatches on the record's class, never on a string.

Everything in them is plain numbers, strings and tuples (or the batch-LS results, which
pickle as they are): they cross a process boundary."""

from typing import TYPE_CHECKING, Any, NamedTuple

if TYPE_CHECKING:
    from service.fdi.bls import WindowResult
    from service.fdi.identification import Estimates


class FrameRecord(NamedTuple):
    """A frame handed to the node (``sent`` False, one ``handle`` call) or produced by it."""

    sent: bool
    t_ns: int
    call: int
    arbitration_id: int
    data: bytes
    extended: bool
    remote: bool
    error: bool
    clock_s: float


class TickBatch(NamedTuple):
    """Up to 100 ``tick`` calls: (call number, clock [s]) each; ``t_ns`` the first's."""

    t_ns: int
    ticks: list[tuple[int, float]]


class ResultSnapshot(NamedTuple):
    """A pipeline step's result, as the log keeps it."""

    command: float
    velocity_estimate_m_per_s: float
    z1_m: float
    z2_m_per_s: float
    z3: float
    saturated: bool
    fault: "FaultSnapshot | None"


class FaultSnapshot(NamedTuple):
    alarm: bool
    detected_class: str
    isolated: str
    size: float
    detection_time_s: float | None
    isolation_time_s: float | None
    confidence: float = 0.0


class ControlSnapshot(NamedTuple):
    """The controller's state: estimates, command parts, adaptation, compensation."""

    theta: list[float]
    u_n: float
    u_r: float
    adaptation_held: bool
    compensation_kind: str
    compensation_blend: float
    theta_4f: float


class Snapshot(NamedTuple):
    """The service's per-sample state after a sensor frame (``/service/sample``)."""

    t_s: float
    result: ResultSnapshot
    reference: tuple[float, float, float]  # position, velocity, acceleration
    measurement: tuple[float, float, float]  # position, P1, P2 (as corrected)
    control: ControlSnapshot
    channels: tuple[Any, ...]  # (residual, threshold, alarm) of P1, P2 and the velocity
    drift_deviation_m_per_s: float | None
    accommodating: str
    safe_stop: bool
    comm_fault: str
    service_state: str
    active_test: tuple[str, str, bool] = ("NONE", "NONE", False)
    """The active test's state (FAULT_STATUS.TestState), its kind, and whether the machine
    permits one."""


class SampleRecord(NamedTuple):
    t_ns: int
    snapshot: Snapshot


class WindowRecord(NamedTuple):
    """A batch-LS window and the estimates after it (``/service/bls``)."""

    t_ns: int
    window: "WindowResult"
    estimates: "Estimates"


class EventRecord(NamedTuple):
    """An event (``/events``): never dropped."""

    t_ns: int
    t_s: float
    kind: str
    detail: str
    value: float | None
    test_state: str = "NONE"
    """The active test's state when it happened (FAULT_STATUS.TestState)."""


class ActiveTestRecord(NamedTuple):
    """One finished active test (``/service/active_test``): ``report`` its
    ``TestReport.as_dict()``; like the events, never dropped."""

    t_ns: int
    t_s: float
    report: dict[str, Any]


Record = FrameRecord | TickBatch | SampleRecord | WindowRecord
"""What the bounded queue holds (events and test reports have their own queue)."""
