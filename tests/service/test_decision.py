"""The fault decision without latching (service/fdi/decision.py): the first isolation is
kept, a fault of another class after the watch is armed is reported as a second fault,
one of the same class is not, and an unexplained hypothesis ends as UNKNOWN."""

from dbc.messages import DetectedClass, IsolatedFault
from service.fdi.decision import Decision, Detector

LEAK, E1 = IsolatedFault.INTERNAL_LEAKAGE, IsolatedFault.EXTERNAL_LEAKAGE_1
BIAS, AIR = IsolatedFault.P1_SENSOR_BIAS, IsolatedFault.CONTAMINATION_AIR


def _isolated(fault: IsolatedFault = LEAK) -> Decision:
    d = Decision(timeout_s=3.0)
    d.detect(1.0, Detector.COMPONENT, fault)
    d.isolate(1.5, fault, 5e-12)
    return d


def test_without_a_watch_the_first_isolation_is_kept() -> None:
    d = _isolated()
    d.detect(5.0, Detector.JUMP, BIAS)
    d.isolate(5.0, BIAS, 2e5)
    assert d.status.isolated is LEAK and d.earlier == []
    d.isolate(6.0, LEAK, 6e-12)  # the same fault refreshes its size
    assert d.status.size == 6e-12 and d.status.isolation_time_s == 1.5


def test_a_second_fault_of_another_class_is_reported_after_the_settling() -> None:
    d = _isolated()
    d.watch(2.0, settle_s=2.0)
    d.isolate(3.0, BIAS, 2e5)  # still settling: not a second fault
    assert d.status.isolated is LEAK
    d.detect(4.5, Detector.COMPONENT, E1)  # the leakage family again: masked
    d.isolate(4.5, E1, 3e-12)
    assert d.status.isolated is LEAK and d.status.detection_time_s == 1.0
    d.detect(5.0, Detector.JUMP, BIAS)
    assert d.status.detection_time_s == 5.0 and d.status.isolated is IsolatedFault.NONE
    d.isolate(5.02, BIAS, 2e5)
    assert d.status.isolated is BIAS and d.status.detected_class is DetectedClass.SENSOR
    assert [s.isolated for s in d.earlier] == [LEAK]


def test_residuals_alone_open_no_second_fault_and_an_unisolated_one_ends_as_unknown() -> None:
    d = _isolated(AIR)
    d.watch(2.0, settle_s=0.0)
    d.detect(3.0, Detector.RESIDUAL)  # the first fault's model error: not a second fault
    assert d.status.isolated is AIR and d.earlier == []
    d.detect(4.0, Detector.COMPONENT, IsolatedFault.UNKNOWN)  # a leakage, path not settled
    d.isolate(4.5, IsolatedFault.CONTAMINATION_WATER, 4e8)  # the same (fluid) family
    d.tick(6.9)  # within the isolation timeout (3 s): still being isolated
    assert d.status.isolated is IsolatedFault.NONE
    d.tick(7.1)
    assert d.status.isolated is IsolatedFault.UNKNOWN and d.status.detection_time_s == 4.0
    assert d.earlier[0].isolated is AIR


def test_unexplained_reports_unknown_and_keeps_the_hypothesis() -> None:
    d = _isolated()
    d.watch(2.0, settle_s=0.0)
    d.unexplained(9.0)
    assert d.status.isolated is IsolatedFault.UNKNOWN and d.status.isolation_time_s == 9.0
    assert d.earlier[0].isolated is LEAK and not d.watching
