"""The fault decision of one threshold variant: first detection, then isolation; once a
fault is isolated and the service has it in its model, a watch for a fault of another
class (docs/fdi.md, section I, "After the first fault")."""

import dataclasses
import math
from dataclasses import dataclass
from enum import StrEnum

from dbc.catalogue import CATALOGUE, Family
from dbc.messages import DetectedClass, IsolatedFault, StandstillTest


class Detector(StrEnum):
    """What raised an alarm (the strings appear in ``ehfdi evaluate``'s output)."""

    RESIDUAL = "residual"
    COMPONENT = "component"
    JUMP = "jump"
    STUCK = "stuck"
    OBSERVER = "observer"
    NULL = "null"


#: every detector, in the order the evaluation lists them
DETECTORS = tuple(Detector)

CLASS_OF: dict[IsolatedFault, DetectedClass] = {f: s.detected_class for f, s in CATALOGUE.items()}
"""The class FAULT_STATUS reports for an isolated fault (from the catalogue)."""
_FAMILY_OF: dict[IsolatedFault, Family] = {f: s.family for f, s in CATALOGUE.items()}


@dataclass(frozen=True, slots=True)
class FdiStatus:
    """What the service reports (FAULT_STATUS / FAULT_ESTIMATE)."""

    alarm: bool = False
    detected_class: DetectedClass = DetectedClass.NONE
    isolated: IsolatedFault = IsolatedFault.NONE
    size: float = 0.0
    detection_time_s: float | None = None
    isolation_time_s: float | None = None
    #: how sure the isolation is, in [0, 1]: 1 once confirmed
    #: by an active test or by two independent detectors, lower for one detector alone
    #: (FAULT_CONFIDENCE.Confidence)
    confidence: float = 0.0


#: the confidence of an isolation one detector made alone, before a test
SINGLE_DETECTOR_CONFIDENCE = 0.5

_UNKNOWN_FAULT = IsolatedFault.UNKNOWN
_NO_FAULT = IsolatedFault.NONE


def _family(fault: IsolatedFault) -> Family:
    """The family a fault counts in for "another class" (dbc/catalogue.py)."""
    return _FAMILY_OF[fault]


class Decision:
    """The decision of one variant: first detection, then isolation. The first isolation
    is kept (a later one of the same fault refreshes its size); after :meth:`watch` a
    detection or isolation of another class is a second fault, reported from then on
    (:attr:`status`), the first kept in :attr:`earlier`."""

    def __init__(self, timeout_s: float, quiet_until_s: float = -math.inf) -> None:
        self.timeout_s = timeout_s
        self.quiet_until_s = quiet_until_s  # after a withdrawal: let the loop settle first
        self.status = FdiStatus()
        #: the detector that raised the detection, None before
        self.detected_by: Detector | None = None
        #: per detector, the time of its first alarm (outside quiet periods)
        self.first_alarm_s: dict[Detector, float] = {}
        #: the faults reported before the current one (a second fault's predecessor)
        self.earlier: list[FdiStatus] = []
        self._watch_from_s: float | None = None  # watching for a second fault from then
        self._masked: set[Family] = set()
        #: per fault, the detectors that pointed to it (two agreeing confirm it)
        self._pointed: dict[IsolatedFault, set[Detector]] = {}

    @property
    def watching(self) -> bool:
        return self._watch_from_s is not None

    def watch(self, t_s: float, settle_s: float) -> None:
        """The isolated fault is in the model now (compensated, corrected, or held in the
        reconstructions): from ``t_s + settle_s`` an alarm it does not explain is a second
        fault. Faults of its class are not (they are the same fault seen again)."""
        iso = self.status.isolated
        if iso in (_NO_FAULT, _UNKNOWN_FAULT) or self._watch_from_s is not None:
            return
        self._masked.add(_family(iso))
        self._watch_from_s = t_s + settle_s

    def masks(self, fault: IsolatedFault) -> bool:
        """A fault of a class already reported (not a second one)."""
        if fault is _UNKNOWN_FAULT:  # a leakage whose path is not settled yet
            return Family.LEAKAGE in self._masked
        return _family(fault) in self._masked

    def _second(self, t_s: float) -> bool:
        """A new alarm at ``t_s`` opens a second fault's decision (watching, settled, and
        the current one isolated)."""
        w = self._watch_from_s
        if w is None or t_s < w:
            return False
        iso = self.status.isolated
        if iso in (_NO_FAULT, _UNKNOWN_FAULT):
            return False
        self.earlier.append(self.status)
        self._watch_from_s = None  # one second fault; a third is not watched for
        return True

    def detect(self, t_s: float, by: Detector, fault: IsolatedFault | None = None) -> None:
        """An alarm of ``by`` (pointing to ``fault`` when it names one). A residual alarm
        alone does not open a second fault: after a first fault the residuals carry its
        model error (an estimate that lags, a loop it degrades), so a second fault needs
        a detector with a signature (docs/fdi.md, "After the first fault")."""
        if t_s < self.quiet_until_s or (fault is not None and self.masks(fault)):
            return
        if fault is not None:
            self._pointed.setdefault(fault, set()).add(by)
        if by not in self.first_alarm_s:
            self.first_alarm_s[by] = t_s
        if self.status.detection_time_s is None or (by is not Detector.RESIDUAL
                                                    and self._second(t_s)):
            self.detected_by = by
            self.status = FdiStatus(True, DetectedClass.UNKNOWN, IsolatedFault.NONE, 0.0, t_s, None)

    def isolate(self, t_s: float, fault: IsolatedFault, size: float) -> None:
        if t_s < self.quiet_until_s:
            return
        s = self.status
        if s.isolated not in (IsolatedFault.NONE, IsolatedFault.UNKNOWN):
            if s.isolated is fault:
                self.status = FdiStatus(True, s.detected_class, fault, size, s.detection_time_s,
                                        s.isolation_time_s,
                                        max(s.confidence, self.agreement(fault)))
                return
            if self.masks(fault) or not self._second(t_s):
                return
            self.status = FdiStatus(True, CLASS_OF[fault], fault, size, t_s, t_s,
                                    self.agreement(fault))
            return
        if self.earlier and self.masks(fault):
            return  # a second fault's decision is not the first seen again
        det = s.detection_time_s if s.detection_time_s is not None else t_s
        self.status = FdiStatus(True, CLASS_OF[fault], fault, size, det, t_s,
                                self.agreement(fault))

    def agreement(self, fault: IsolatedFault) -> float:
        """The confidence of an isolation before any test: 1 when two independent detectors
        pointed to the fault, or when its detector's evidence needs no test (a frozen
        reading; the catalogue names no test); 0.5 for one detector alone."""
        if fault is not IsolatedFault.UNKNOWN and CATALOGUE[fault].test is StandstillTest.NONE:
            return 1.0
        return 1.0 if len(self._pointed.get(fault, ())) >= 2 else SINGLE_DETECTOR_CONFIDENCE

    def confirm(self, t_s: float, confidence: float = 1.0) -> None:
        """An active test confirmed the isolated fault."""
        self.status = dataclasses.replace(self.status, confidence=confidence)

    def reisolate(self, t_s: float, fault: IsolatedFault, size: float) -> None:
        """An active test found another fault than the one isolated: it is reported from now
        on, confirmed; the one isolated before is dropped (it was the test's suspicion, not
        a fault of its own)."""
        s = self.status
        det = s.detection_time_s if s.detection_time_s is not None else t_s
        self.status = FdiStatus(True, CLASS_OF[fault], fault, size, det, t_s, 1.0)

    def not_confirmed(self, t_s: float, confidence: float) -> None:
        """An active test did not confirm the isolation (the axis as commissioned, or the
        test could not tell): reported with the lower confidence, not accommodated."""
        self.status = dataclasses.replace(self.status, confidence=confidence)

    def unexplained(self, t_s: float) -> None:
        """The fault hypothesis in force does not explain the data (the accommodation
        check): reported as an unknown fault from now on."""
        s = self.status
        det = s.detection_time_s if s.detection_time_s is not None else t_s
        if s.isolated is not IsolatedFault.UNKNOWN:
            self.earlier.append(s)
        self.status = FdiStatus(True, DetectedClass.UNKNOWN, IsolatedFault.UNKNOWN, 0.0, det, t_s)
        self._watch_from_s = None

    def tick(self, t_s: float) -> None:
        s = self.status
        if (s.detection_time_s is not None and s.isolated is IsolatedFault.NONE
                and t_s - s.detection_time_s > self.timeout_s):
            self.status = FdiStatus(True, DetectedClass.UNKNOWN, IsolatedFault.UNKNOWN, 0.0,
                                    s.detection_time_s, t_s)
