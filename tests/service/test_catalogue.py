"""The fault catalogue (dbc/catalogue.py) is complete, and every table derived from it
agrees with it: a fault class added to the enums but not to the catalogue, or a strategy
without its module, fails here."""

import pytest

from dbc.catalogue import CAMPAIGN_DRAWS, CATALOGUE, SPECS, DrawScale, Family, Parameter, Strategy
from dbc.messages import DetectedClass, FaultKind, IsolatedFault
from ehfdi.campaign.draw import FAMILY, FAULT_CLASSES, magnitude_of
from ehfdi.campaign.report import COMPONENT_CLASSES
from service.accommodation.strategies import (
    COMPONENT_FAULTS,
    CORRECTION_OF,
    CORRECTIONS,
    STRATEGIES,
    STRATEGY_OF,
)
from service.accommodation.strategy import Room
from service.config import ServiceConfig
from service.fdi.decision import CLASS_OF
from service.fdi.isolation import PARAMETER_FAULTS
from service.fdi.monitor import CONTAMINATIONS, LEAK_FAULTS, MODEL_FAULTS
from service.recording.report import size_text
from sim_node.faults import UNITS

#: the detected class of each family (the leakages report two classes)
FAMILY_CLASSES = {
    Family.NONE: {DetectedClass.NONE},
    Family.LEAKAGE: {DetectedClass.LEAKAGE, DetectedClass.EXTERNAL_LEAKAGE},
    Family.FLUID: {DetectedClass.CONTAMINATION},
    Family.VALVE: {DetectedClass.VALVE},
    Family.SENSOR: {DetectedClass.SENSOR},
    Family.UNKNOWN: {DetectedClass.UNKNOWN},
}


def test_every_isolated_fault_has_one_spec() -> None:
    faults = [s.fault for s in SPECS]
    assert len(faults) == len(set(faults)), "a fault with two specs"
    assert set(faults) == set(IsolatedFault), set(IsolatedFault) ^ set(faults)


@pytest.mark.parametrize("fault", list(IsolatedFault), ids=lambda f: f.name)
def test_spec_is_consistent(fault: IsolatedFault) -> None:
    spec = CATALOGUE[fault]
    assert spec.detected_class in FAMILY_CLASSES[spec.family]
    assert CLASS_OF[fault] is spec.detected_class
    if spec.held_in_model:  # the reconstructions can hold only a model parameter
        assert spec.moves is not None
    # every fault has a report unit (a report of an unknown size prints a number)
    assert size_text(fault.name, 1.0) == spec.display(1.0)


def test_every_strategy_has_its_module() -> None:
    assert set(STRATEGIES) == set(Strategy) - {Strategy.REPORT}
    for strategy, impl in STRATEGIES.items():
        assert (impl.room is Room.MEASUREMENT) == (strategy in CORRECTIONS), strategy
    for fault, spec in CATALOGUE.items():
        if spec.strategy is Strategy.REPORT:
            assert fault not in STRATEGY_OF
        else:
            assert STRATEGY_OF[fault] is STRATEGIES[spec.strategy]
        assert (fault in CORRECTION_OF) == (spec.strategy in CORRECTIONS)


def test_derived_fault_sets() -> None:
    by = {p: {s.fault for s in SPECS if s.moves is p} for p in Parameter}
    assert by[Parameter.LEAKAGE] == LEAK_FAULTS
    assert by[Parameter.BULK_MODULUS] == CONTAMINATIONS
    assert by[Parameter.BULK_MODULUS] | by[Parameter.FLOW_GAIN] == PARAMETER_FAULTS
    assert {s.fault for s in SPECS if s.held_in_model} == MODEL_FAULTS
    controller = (Strategy.LEAKAGE, Strategy.CONTAMINATION)
    assert {s.fault for s in SPECS if s.strategy in controller} == COMPONENT_FAULTS


def test_campaign_classes_follow_the_catalogue(cfg: ServiceConfig) -> None:
    assert [c.name for c in FAULT_CLASSES] == [d.name for _, d in CAMPAIGN_DRAWS]
    assert len(FAMILY) == len(FAULT_CLASSES), "two draws with one name"
    for c, (spec, draw) in zip(FAULT_CLASSES, CAMPAIGN_DRAWS, strict=True):
        assert c.expected is spec.fault and c.kind is draw.kind and FAMILY[c.name] == spec.family
        assert 0.0 < draw.low <= draw.high
        magnitude = magnitude_of(c, draw.low, cfg)
        assert (magnitude is None) == (draw.scale is DrawScale.NONE)
        assert draw.kind in UNITS  # the simulator can inject it
    assert set(COMPONENT_CLASSES) == {d.name for s, d in CAMPAIGN_DRAWS if s.family != Family.SENSOR}


def test_every_fault_kind_is_known_to_the_simulator() -> None:
    assert set(UNITS) == set(FaultKind)
