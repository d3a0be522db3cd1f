"""Topics of an ehfdi MCAP log and their JSON Schemas (``jsonschema`` encoding).

Every message is a JSON object whose numbers are JSON numbers (never NaN: a quantity that
does not exist yet is ``null``), so that Foxglove's plot panels can show any field. The
schemas are registered in the file; ``tests/service/test_recording.py`` validates every message
of a log against them.
"""

from typing import Any

from cantools.database import Database

from dbc.messages import IsolatedFault, StandstillTest, TestState
from service.events import EventKind
from service.model import THETA_NAMES

PROFILE = "ehfdi"
TOPIC_RX = "/can/rx"
TOPIC_TX = "/can/tx"
TOPIC_TICK = "/service/tick"
TOPIC_SAMPLE = "/service/sample"
TOPIC_BLS = "/service/bls"
TOPIC_EVENTS = "/service/events"
TOPIC_RECORDER = "/service/recorder"
TOPIC_ACTIVE_TEST = "/service/active_test"
DECODED_PREFIX = "/decoded/"

JsonSchema = dict[str, Any]

_NUM: JsonSchema = {"type": "number"}
_INT: JsonSchema = {"type": "integer"}
_BOOL: JsonSchema = {"type": "boolean"}
_STR: JsonSchema = {"type": "string"}
_NUM_OR_NULL: JsonSchema = {"type": ["number", "null"]}


def _obj(props: dict[str, JsonSchema], title: str = "") -> JsonSchema:
    out: JsonSchema = {"type": "object", "properties": props, "required": sorted(props),
                       "additionalProperties": False}
    if title:
        out["title"] = title
    return out


CAN_FRAME = _obj({
    "timestamp_ns": _INT, "clock_s": _NUM, "id": _INT, "extended": _BOOL, "remote": _BOOL, "error": _BOOL,
    "dlc": _INT, "data": {"type": "array", "items": {"type": "integer", "minimum": 0,
                                                     "maximum": 255}},
    "call": _INT,
}, "ehfdi.CanFrame")

def can_frame(t_ns: int, clock_s: float, arbitration_id: int, extended: bool, remote: bool,
              error: bool, data: bytes, call: int) -> dict[str, Any]:
    """One CAN_FRAME message."""
    return {"timestamp_ns": t_ns, "clock_s": clock_s, "id": arbitration_id,
            "extended": extended, "remote": remote, "error": error, "dlc": len(data),
            "data": list(data), "call": call}


TICK = _obj({"calls": {"type": "array", "items": _INT},
             "clock_s": {"type": "array", "items": _NUM}}, "ehfdi.Ticks")

_CHANNEL = _obj({"residual": _NUM, "threshold": _NUM, "alarm": _BOOL})
_TEST_STATE: JsonSchema = {"type": "string", "enum": [s.name for s in TestState]}
_TEST_KIND: JsonSchema = {"type": "string", "enum": [k.name for k in StandstillTest]}
_FAULT: JsonSchema = {"type": "string", "enum": [f.name for f in IsolatedFault]}
_THETA = _obj({n: _NUM for n in THETA_NAMES})

SAMPLE = _obj({
    "t_s": _NUM,
    "reference": _obj({"position_m": _NUM, "velocity_m_per_s": _NUM,
                       "acceleration_m_per_s2": _NUM}),
    "measurement": _obj({"position_m": _NUM, "p1_pa": _NUM, "p2_pa": _NUM}),
    "velocity_estimate_m_per_s": _NUM,
    "z1_m": _NUM, "z2_m_per_s": _NUM, "z3": _NUM,
    "u": _NUM, "u_n": _NUM, "u_r": _NUM, "saturated": _BOOL,
    "theta": _THETA,
    "adaptation_held": _BOOL,
    "compensation": _obj({"kind": _STR, "blend": _NUM, "theta_4f": _NUM}),
    "residuals": _obj({"p1": _CHANNEL, "p2": _CHANNEL, "velocity": _CHANNEL}),
    "drift_deviation_m_per_s": _NUM_OR_NULL,
    "fault": _obj({"alarm": _BOOL, "detected_class": _STR, "isolated": _STR, "size": _NUM,
                   "detection_time_s": _NUM_OR_NULL, "isolation_time_s": _NUM_OR_NULL,
                   "confidence": _NUM, "test_state": _TEST_STATE}),
    "accommodation": _obj({"state": _STR, "accommodating": _STR}),
    "comm_fault": _STR,
    "service_state": _STR,
    "active_test": _obj({"kind": _TEST_KIND, "permitted": _BOOL}),
}, "ehfdi.Sample")

_FIT = _obj({"theta": {"type": "array", "items": _NUM}, "sigma": {"type": "array",
                                                                  "items": _NUM_OR_NULL},
             "lambda_min": _NUM, "updated": _BOOL, "reason": _STR})

BLS = _obj({
    "t_s": _NUM, "best_leak": _STR,
    "fits": _obj({n: _FIT for n in ("leak_I", "leak_E1", "leak_E2", "chambers", "force")}),
    "estimates": _obj({"bulk_modulus_pa": _NUM, "flow_gain_factor": _NUM,
                       "internal_leakage_m3_per_s_pa": _NUM_OR_NULL,
                       "mass_kg": _NUM_OR_NULL, "accepted_windows": _INT}),
}, "ehfdi.BatchLeastSquares")

EVENT = _obj({
    # the service's events (service/events.py: an oscillation's reaction, an active test's
    # end among them) and the runtime's start and stop
    "t_s": _NUM, "kind": {"type": "string", "enum": ["start", *map(str, EventKind), "stop"]},
    "detail": _STR, "value": _NUM_OR_NULL, "test_state": _TEST_STATE,
}, "ehfdi.Event")

#: one finished active test (``TestReport.as_dict()``, service/active_tests/report.py),
#: logged at service time ``t_s`` of the sample it ended in
ACTIVE_TEST = _obj({
    "t_s": _NUM, "kind": _TEST_KIND, "outcome": _TEST_STATE,
    "requested_s": _NUM, "started_s": _NUM, "ended_s": _NUM,
    "suspected": _FAULT, "verdict": _FAULT, "size": _NUM_OR_NULL, "confidence": _NUM,
    "motion_m": _NUM, "reason": _STR,
    "estimates": {"type": "object", "additionalProperties": _NUM_OR_NULL},
}, "ehfdi.ActiveTest")

RECORDER = _obj({"queued": _INT, "written": _INT, "dropped": _INT, "queue_depth": _INT},
                "ehfdi.RecorderStats")

FIXED_TOPICS: dict[str, JsonSchema] = {
    TOPIC_RX: CAN_FRAME, TOPIC_TX: CAN_FRAME, TOPIC_TICK: TICK, TOPIC_SAMPLE: SAMPLE,
    TOPIC_BLS: BLS, TOPIC_EVENTS: EVENT, TOPIC_RECORDER: RECORDER,
}
#: topics registered with their first message (a log without active tests has none)
LATER_TOPICS: dict[str, JsonSchema] = {TOPIC_ACTIVE_TEST: ACTIVE_TEST}


def decoded_schema(db: Database, name: str) -> JsonSchema:
    """Schema of one DBC message's decoded signals (physical values, choices as numbers).
    Multiplexed signals are only present with their multiplexer value, so only the
    multiplexers are required."""
    msg = db.get_message_by_name(name)
    props: JsonSchema = {}
    required = []
    for s in msg.signals:
        props[s.name] = _NUM
        if not s.multiplexer_ids:
            required.append(s.name)
    return {"type": "object", "title": f"ehfdi.dbc.{name}", "properties": props,
            "required": sorted(required), "additionalProperties": False}
