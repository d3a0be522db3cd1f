"""The messages of the ehfdi CAN contract (``dbc/ehfdi.dbc``) as typed records.

Enumerations are ``IntEnum`` classes named after the DBC's VAL_ tables (``ENUM_SIGNALS``
says which signal each mirrors); messages are NamedTuples (the two per-sample ones) or
frozen dataclasses with SI units in their field names. :class:`Rejected` is what a decode
returns for a frame it does not accept. No encoding here: ``dbc/codec.py``.
"""

from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from types import MappingProxyType
from typing import Final, NamedTuple, Self, TypeAlias

# --- enumerations (must equal the DBC's VAL_ tables, see ENUM_SIGNALS) -------------


class NodeState(IntEnum):
    """CiA 408-style device state of the valve node (SENSOR_DATA, NODE_STATUS)."""

    NOT_READY = 0
    INIT = 1
    DISABLED = 2
    HOLD = 3
    ACTIVE = 4
    FAULT_REACTION = 5
    FAULT_HOLD = 6
    FAULT_DISABLED = 7


class ControlWord(IntEnum):
    """State request of the service to the node (VALVE_CMD)."""

    DISABLE = 0
    HOLD = 1
    ACTIVE = 2
    RESET_FAULT = 3


class FaultReaction(IntEnum):
    """Fault reaction in force on the node (NODE_STATUS)."""

    NONE = 0
    COMMAND_TIMEOUT_CENTRE = 1
    INVALID_COMMAND_CENTRE = 2


class ServiceState(IntEnum):
    """State of the supervisory service (SERVICE_STATUS)."""

    INIT = 0
    RUNNING = 1
    SAFE_STATE = 2
    STOPPING = 3


class CommFault(IntEnum):
    """Communication health seen by the service (SERVICE_STATUS)."""

    OK = 0
    DEGRADED = 1
    TIMEOUT = 2


class ControllerKind(IntEnum):
    """Position controller in use by the service (SERVICE_STATUS.Controller)."""

    ARC = 0
    PID = 1
    P = 2


class DetectedClass(IntEnum):
    """Class of the detected fault (FAULT_STATUS)."""

    NONE = 0
    LEAKAGE = 1
    CONTAMINATION = 2
    EXTERNAL_LEAKAGE = 3
    SENSOR = 4
    VALVE = 5
    UNKNOWN = 6
    COMMUNICATION = 7


class IsolatedFault(IntEnum):
    """Isolated fault (FAULT_STATUS, FAULT_ESTIMATE)."""

    NONE = 0
    INTERNAL_LEAKAGE = 1
    CONTAMINATION_AIR = 2
    CONTAMINATION_WATER = 3
    EXTERNAL_LEAKAGE_1 = 4
    EXTERNAL_LEAKAGE_2 = 5
    P1_SENSOR_BIAS = 6
    P2_SENSOR_BIAS = 7
    POSITION_SENSOR_DRIFT = 8
    P1_SENSOR_STUCK = 9
    P2_SENSOR_STUCK = 10
    POSITION_SENSOR_BIAS = 11
    POSITION_SENSOR_STUCK = 12
    VALVE_GAIN_LOSS = 13
    UNKNOWN = 14
    VALVE_SPOOL_FAULT = 15
    """The spool does not follow its setpoint (seen on a valve that reports its spool
    position: the CiA 408 profile, service/fdi/spool.py)."""
    VALVE_NULL_SHIFT = 16
    """The valve's hydraulic null has moved (wear, silting): the axis holds with a steady
    command offset (service/fdi/null_shift.py)."""


class AccommodationState(IntEnum):
    """Fault accommodation of the service (FAULT_STATUS.Accommodation)."""

    OFF = 0
    ACTIVE = 1
    SAFE_STOP = 2
    #: held because the position reading's correction is beyond its limit without an
    #: absolute reference: the axis must be homed (docs/accommodation.md)
    HOMING_REQUIRED = 3


class TestState(IntEnum):
    """The active standstill test for the current fault (FAULT_STATUS.TestState;
    docs/fdi.md, "Active standstill tests")."""

    __test__ = False  # (not a test class: pytest collects names starting with "Test")

    NONE = 0
    #: a test is wanted: waiting for the machine's permission (or for a dwell)
    WAITING = 1
    RUNNING = 2
    #: the test confirmed the isolated fault
    CONFIRMED = 3
    #: the test pointed to another fault: that one is reported, confirmed
    REISOLATED = 4
    #: the test found the axis as commissioned: the alarm stays reported, not accommodated
    NOT_CONFIRMED = 5
    #: the test could not tell (too little signal, two hypotheses alike)
    INCONCLUSIVE = 6
    #: abandoned: motion beyond its limit, a lost frame, the permission withdrawn, timeout
    ABORTED = 7


class StandstillTest(IntEnum):
    """Which active test runs (the log; FAULT_ESTIMATE.TestKind)."""

    NONE = 0
    #: the valve at its identified null: internal against external leakage, null shift
    NULL_HOLD = 1
    #: a small spool step: the flow gain
    FLOW_STEP = 2
    #: a short spool pulse, then the valve closed: the oil's stiffness (air against water)
    PRESSURE_STEP = 3
    #: the valve at null, the reading's velocity against the flows' (position drift)
    STANDSTILL_VELOCITY = 4
    #: the rates consistent at rest, the bias's channel from the observer bank
    PRESSURE_CONSISTENCY = 5


class FaultKind(IntEnum):
    """Injectable fault of the simulated node (FAULT_INJECT, FAULT_INJECT_ACK).

    Bit ``k`` of ``FaultInjectAck.active_faults`` is kind ``k``.
    """

    INTERNAL_LEAKAGE = 1
    BULK_MODULUS = 2
    EXTERNAL_LEAKAGE_1 = 3
    EXTERNAL_LEAKAGE_2 = 4
    P1_BIAS = 5
    P2_BIAS = 6
    POSITION_DRIFT = 7
    P1_STUCK = 8
    P2_STUCK = 9
    POSITION_BIAS = 10
    POSITION_STUCK = 11
    VALVE_GAIN = 12
    VALVE_NULL_SHIFT = 13


class InjectAction(IntEnum):
    """What a FAULT_INJECT request asks for."""

    INJECT = 0
    CLEAR = 1
    CLEAR_ALL = 2


class InjectResult(IntEnum):
    """Outcome of a fault injection request (FAULT_INJECT_ACK.Result)."""

    ACCEPTED = 0
    INJECTION_DISABLED = 1
    UNKNOWN_KIND = 2
    BAD_MAGNITUDE = 3
    BAD_MAC = 4
    STALE_FRESHNESS = 5
    WRONG_SENDER = 6


class RejectReason(IntEnum):
    """Why a received frame was rejected (not a DBC table)."""

    UNKNOWN_ID = 0
    LENGTH = 1
    CRC = 2
    COUNTER = 3
    RANGE = 4
    OTHER = 5


ENUM_SIGNALS: Final[Mapping[type[IntEnum], tuple[tuple[str, str], ...]]] = MappingProxyType(
    {
        NodeState: (("SENSOR_DATA", "NodeState"), ("NODE_STATUS", "State")),
        ControlWord: (("VALVE_CMD", "ControlWord"),),
        FaultReaction: (("NODE_STATUS", "FaultReaction"),),
        ServiceState: (("SERVICE_STATUS", "State"),),
        CommFault: (("SERVICE_STATUS", "CommFault"),),
        ControllerKind: (("SERVICE_STATUS", "Controller"),),
        DetectedClass: (("FAULT_STATUS", "DetectedClass"),),
        IsolatedFault: (("FAULT_STATUS", "IsolatedFault"), ("FAULT_ESTIMATE", "IsolatedFault"),
                        ("FAULT_CONFIDENCE", "IsolatedFault")),
        AccommodationState: (("FAULT_STATUS", "Accommodation"),),
        TestState: (("FAULT_STATUS", "TestState"),),
        StandstillTest: (("FAULT_ESTIMATE", "TestKind"),),
        FaultKind: (("FAULT_INJECT", "FaultKind"), ("FAULT_INJECT_ACK", "FaultKind")),
        InjectAction: (("FAULT_INJECT", "Action"), ("FAULT_INJECT_ACK", "Action")),
        InjectResult: (("FAULT_INJECT_ACK", "Result"),),
    }
)
"""Enumeration -> the (message, signal) pairs whose VAL_ table it mirrors."""


# --- messages ----------------------------------------------------------------------


class SensorData(NamedTuple):
    """SENSOR_DATA (0x181, node -> service, every 1 ms), E2E protected.

    ``position_m``: rod position x_L [m], 0 at mid-stroke, +-0.12, resolution 1 um.
    ``p1_pa``/``p2_pa``: head/rod chamber gauge pressure [Pa], 0..10 MPa, resolution 1 kPa.
    (A NamedTuple like ValveCommand, the two per-sample messages: as immutable as a
    frozen dataclass and built several times faster.)
    """

    counter: int
    node_state: NodeState
    position_m: float
    p1_pa: float
    p2_pa: float
    reference_mark: bool = False
    """The rod passed the axis' reference (index) mark during the period before this
    sample (an axis without a mark never sets it)."""


class ValveCommand(NamedTuple):
    """VALVE_CMD (0x201, service -> node, one per sensor frame), E2E protected.

    ``sensor_counter``: counter of the SENSOR_DATA frame answered (lockstep pairing).
    ``spool_setpoint``: normalised valve command u in [-1, 1] [1], resolution 2**-14;
    positive opens P->A (chamber 1).
    """

    counter: int
    sensor_counter: int
    control_word: ControlWord
    spool_setpoint: float


@dataclass(frozen=True, slots=True)
class SupplyData:
    """SUPPLY_DATA (0x281, node -> service, every 10 ms, optional), E2E protected.

    ``supply_pressure_pa``: supply pressure at the valve's P port (gauge) [Pa],
    0..40 MPa, resolution 1 kPa. A node without a supply transducer does not send it; the
    service then bounds the supply by its configured set (docs/fdi.md, "Supply pressure").
    """

    counter: int
    supply_pressure_pa: float


@dataclass(frozen=True, slots=True)
class RejectCounts:
    """Rejected received frames by reason (full counts; on the wire modulo 256).

    Mapping from :class:`RejectReason`: CRC -> crc, COUNTER -> counter, LENGTH ->
    length, RANGE -> range, UNKNOWN_ID and OTHER -> other.
    """

    crc: int = 0
    counter: int = 0
    length: int = 0
    range: int = 0
    other: int = 0

    @classmethod
    def from_reasons(cls, counts: Mapping[RejectReason, int]) -> Self:
        """Fold per-reason counts into the five wire counters (see class doc)."""
        return cls(
            crc=counts.get(RejectReason.CRC, 0),
            counter=counts.get(RejectReason.COUNTER, 0),
            length=counts.get(RejectReason.LENGTH, 0),
            range=counts.get(RejectReason.RANGE, 0),
            other=counts.get(RejectReason.UNKNOWN_ID, 0) + counts.get(RejectReason.OTHER, 0),
        )

    def __add__(self, other: "RejectCounts") -> "RejectCounts":
        """The counts of two receivers together (a port with a second one)."""
        return RejectCounts(self.crc + other.crc, self.counter + other.counter,
                            self.length + other.length, self.range + other.range,
                            self.other + other.other)


@dataclass(frozen=True, slots=True)
class NodeStatus:
    """NODE_STATUS (0x701, node heartbeat, every 50 ms), E2E protected.

    ``rejected``: the node's reject counters (decoded values are modulo 256).
    """

    counter: int
    state: NodeState
    fault_reaction: FaultReaction
    injection_enabled: bool
    lockstep: bool
    rejected: RejectCounts


@dataclass(frozen=True, slots=True)
class ServiceStatus:
    """SERVICE_STATUS (0x710, service heartbeat, every 50 ms), E2E protected."""

    counter: int
    state: ServiceState
    comm_fault: CommFault
    controller: ControllerKind
    rejected: RejectCounts


@dataclass(frozen=True, slots=True)
class FaultStatus:
    """FAULT_STATUS (0x090, service, every 100 ms and on change), E2E protected.

    ``detection_time_s``: service time of the first alarm of the current fault [s],
    0 when none; 0..4294967.295 s, resolution 1 ms.
    """

    counter: int
    detected_class: DetectedClass
    isolated_fault: IsolatedFault
    accommodation: AccommodationState
    alarm: bool
    detection_time_s: float
    #: the active standstill test for the current fault (NONE: none wanted)
    test_state: TestState = TestState.NONE


@dataclass(frozen=True, slots=True)
class FaultEstimate:
    """FAULT_ESTIMATE (0x290, service, every 100 ms), E2E protected.

    ``size_estimate``: IEEE float32, in the unit of the isolated fault: m^3/(s*Pa) for
    leakage coefficients, Pa for bulk modulus and pressure biases, m/s for position
    drift, m for position bias, 1 for the valve gain factor.
    """

    counter: int
    isolated_fault: IsolatedFault
    size_estimate: float
    #: how far the corrected position may be off [m]: the position correction applied
    #: since the last absolute reference (0 without one); saturates at 25.5 mm on the bus
    position_uncertainty_m: float = 0.0
    #: the active standstill test running, or the last one run (NONE before any)
    test_kind: StandstillTest = StandstillTest.NONE


@dataclass(frozen=True, slots=True)
class FaultConfidence:
    """FAULT_CONFIDENCE (0x490, service, every 100 ms, with FAULT_STATUS), E2E protected.

    ``confidence``: how sure the isolation of ``isolated_fault`` is, 0..1, resolution 0.005
    (0 when nothing is isolated). FAULT_ESTIMATE has no free bits left for it.
    """

    counter: int
    isolated_fault: IsolatedFault
    confidence: float


@dataclass(frozen=True, slots=True)
class MachineStatus:
    """MACHINE_STATUS (0x210, the machine's controller -> service, every 10 ms), E2E
    protected.

    ``test_permit``: the machine allows the service to hold the axis for an active
    standstill test now. The service takes it as withdrawn when the frame is missing for
    ``runtime.test_permit_timeout_s`` or a frame of it is rejected.
    """

    counter: int
    test_permit: bool


@dataclass(frozen=True, slots=True)
class FaultInject:
    """FAULT_INJECT (0x6E1, tool -> simulated node, event), SecOC-style, no E2E.

    ``ramp_s``: 0 = step, else linear ramp time [s], 0..31.5, resolution 0.5 s.
    ``magnitude``: value of the kind's multiplexed signal, in its unit (leakage
    m^3/(s*Pa), bulk modulus Pa, pressure bias Pa, position drift m/s, position bias m,
    valve gain 1); ``None`` exactly for kinds without one (P1_STUCK, P2_STUCK,
    POSITION_STUCK). CLEAR requests still carry an in-range magnitude (the node ignores
    it), see :meth:`Codec.magnitude_range`.
    ``freshness``: 0..255; ``mac``: 24-bit truncated MAC over bytes 0..4.
    """

    kind: FaultKind
    action: InjectAction
    ramp_s: float
    magnitude: float | None
    freshness: int
    mac: int


@dataclass(frozen=True, slots=True)
class FaultInjectAck:
    """FAULT_INJECT_ACK (0x6E2, node -> tool, event), no E2E.

    ``active_faults``: bit k set when fault kind k is active.
    """

    kind: FaultKind
    action: InjectAction
    result: InjectResult
    freshness: int
    active_faults: int


Message: TypeAlias = (
    SensorData
    | ValveCommand
    | SupplyData
    | NodeStatus
    | ServiceStatus
    | FaultStatus
    | FaultEstimate
    | FaultConfidence
    | MachineStatus
    | FaultInject
    | FaultInjectAck
)
"""Any message of the contract (what :meth:`Codec.encode` takes)."""

Decoded: TypeAlias = Message
"""A successfully decoded frame (what :meth:`Codec.decode` returns unless rejected)."""

MESSAGE_NAMES: Final[Mapping[type[Message], str]] = MappingProxyType(
    {
        SensorData: "SENSOR_DATA",
        ValveCommand: "VALVE_CMD",
        SupplyData: "SUPPLY_DATA",
        NodeStatus: "NODE_STATUS",
        ServiceStatus: "SERVICE_STATUS",
        FaultStatus: "FAULT_STATUS",
        FaultEstimate: "FAULT_ESTIMATE",
        FaultConfidence: "FAULT_CONFIDENCE",
        MachineStatus: "MACHINE_STATUS",
        FaultInject: "FAULT_INJECT",
        FaultInjectAck: "FAULT_INJECT_ACK",
    }
)
"""Dataclass -> DBC message name."""


@dataclass(frozen=True, slots=True)
class Rejected:
    """A received frame that was not accepted; ``detail`` is for logs only."""

    reason: RejectReason
    arbitration_id: int
    detail: str

