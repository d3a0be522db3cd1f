"""A fault once reported stays reported until the evidence that it is gone is as strong as
the evidence that raised it (service/fdi/isolation.py ``ComponentIsolation.gone``;
docs/fdi.md, "Clearing")."""

from dataclasses import replace

from ehfdi.harness import run_closed_loop
from ehfdi.scenario import load_scenario
from service.config import ServiceConfig
from service.events import EventKind

STATUS_CHANGES = (EventKind.DETECTION, EventKind.ISOLATION, EventKind.CLEARED)


def test_leakage_without_a_supply_transducer_is_reported_once_and_stays(
        cfg: ServiceConfig) -> None:
    """L1 without a supply transducer: the supply set widens the leakage fit, which stops
    being confidently outside its set with its estimate unchanged (5.2e-12). Before the
    rule the service cleared it 0.55 s after isolating it and found it again 3.5 s later,
    three times in 12 s."""
    scenario = replace(load_scenario("L1"), supply_sensor=False)
    run = run_closed_loop(scenario, cfg)
    changes = [(t, e.kind) for t, e in run.events if e.kind in STATUS_CHANGES]
    assert [k for _, k in changes] == [EventKind.DETECTION, EventKind.ISOLATION], changes
    assert run.pipeline is not None and run.pipeline.accommodating is not None


def test_a_leakage_that_goes_away_is_still_cleared(cfg: ServiceConfig) -> None:
    run = run_closed_loop(load_scenario("L1_cleared"), cfg)
    kinds = [e.kind for _, e in run.events if e.kind in STATUS_CHANGES]
    assert EventKind.CLEARED in kinds and len(kinds) <= 3, kinds
