"""The single-fault decision of one threshold variant: first detection, then isolation,
latched (docs/fdi.md, section I)."""

import math
from dataclasses import dataclass
from enum import StrEnum

from dbc.messages import DetectedClass, IsolatedFault


class Detector(StrEnum):
    """What raised an alarm (the strings appear in ``ehfdi evaluate``'s output)."""

    RESIDUAL = "residual"
    COMPONENT = "component"
    JUMP = "jump"
    STUCK = "stuck"
    DRIFT = "drift"


#: every detector, in the order the evaluation lists them
DETECTORS = tuple(Detector)

CLASS_OF: dict[IsolatedFault, DetectedClass] = {
    IsolatedFault.NONE: DetectedClass.NONE,
    IsolatedFault.INTERNAL_LEAKAGE: DetectedClass.LEAKAGE,
    IsolatedFault.CONTAMINATION_AIR: DetectedClass.CONTAMINATION,
    IsolatedFault.CONTAMINATION_WATER: DetectedClass.CONTAMINATION,
    IsolatedFault.EXTERNAL_LEAKAGE_1: DetectedClass.EXTERNAL_LEAKAGE,
    IsolatedFault.EXTERNAL_LEAKAGE_2: DetectedClass.EXTERNAL_LEAKAGE,
    IsolatedFault.P1_SENSOR_BIAS: DetectedClass.SENSOR,
    IsolatedFault.P2_SENSOR_BIAS: DetectedClass.SENSOR,
    IsolatedFault.POSITION_SENSOR_DRIFT: DetectedClass.SENSOR,
    IsolatedFault.P1_SENSOR_STUCK: DetectedClass.SENSOR,
    IsolatedFault.P2_SENSOR_STUCK: DetectedClass.SENSOR,
    IsolatedFault.POSITION_SENSOR_BIAS: DetectedClass.SENSOR,
    IsolatedFault.POSITION_SENSOR_STUCK: DetectedClass.SENSOR,
    IsolatedFault.VALVE_GAIN_LOSS: DetectedClass.VALVE,
    IsolatedFault.UNKNOWN: DetectedClass.UNKNOWN,
}
"""The class FAULT_STATUS reports for an isolated fault."""


@dataclass(frozen=True, slots=True)
class FdiStatus:
    """What the service reports (FAULT_STATUS / FAULT_ESTIMATE)."""

    alarm: bool = False
    detected_class: DetectedClass = DetectedClass.NONE
    isolated: IsolatedFault = IsolatedFault.NONE
    size: float = 0.0
    detection_time_s: float | None = None
    isolation_time_s: float | None = None


class Decision:
    """Single-fault decision of one variant: first detection, then isolation, latched."""

    def __init__(self, timeout_s: float, quiet_until_s: float = -math.inf) -> None:
        self.timeout_s = timeout_s
        self.quiet_until_s = quiet_until_s  # after a withdrawal: let the loop settle first
        self.status = FdiStatus()
        #: the detector that raised the detection, None before
        self.detected_by: Detector | None = None
        #: per detector, the time of its first alarm (outside quiet periods)
        self.first_alarm_s: dict[Detector, float] = {}

    def detect(self, t_s: float, by: Detector) -> None:
        if t_s < self.quiet_until_s:
            return
        if by not in self.first_alarm_s:
            self.first_alarm_s[by] = t_s
        if self.status.detection_time_s is None:
            self.detected_by = by
            self.status = FdiStatus(True, DetectedClass.UNKNOWN, IsolatedFault.NONE, 0.0, t_s, None)

    def isolate(self, t_s: float, fault: IsolatedFault, size: float) -> None:
        if t_s < self.quiet_until_s:
            return
        s = self.status
        if s.isolated not in (IsolatedFault.NONE, IsolatedFault.UNKNOWN):
            if s.isolated is fault:
                self.status = FdiStatus(True, s.detected_class, fault, size, s.detection_time_s,
                                        s.isolation_time_s)
            return
        det = s.detection_time_s if s.detection_time_s is not None else t_s
        self.status = FdiStatus(True, CLASS_OF[fault], fault, size, det, t_s)

    def tick(self, t_s: float) -> None:
        s = self.status
        if (s.detection_time_s is not None and s.isolated is IsolatedFault.NONE
                and t_s - s.detection_time_s > self.timeout_s):
            self.status = FdiStatus(True, DetectedClass.UNKNOWN, IsolatedFault.UNKNOWN, 0.0,
                                    s.detection_time_s, t_s)
