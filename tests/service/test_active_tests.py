"""The active standstill tests against the simulated axis (fixed seeds): each test's pair
told apart on the datasheet axis and on two axes drawn off it, the healthy axis as
commissioned, the guards (a lost frame, the motion limit), and the decision's rules."""

import dataclasses
import logging

import pytest
from support import seed_policy

from dbc.messages import DetectedClass, IsolatedFault, StandstillTest
from dbc.messages import TestState as State
from ehfdi.active_test_probe import force_test
from ehfdi.evaluation import draw_plant
from ehfdi.scenario import Scenario, load_scenario
from service.config import ServiceConfig, load_service_config
from service.fdi.decision import Decision, Detector
from sim_node.params import PlantOverrides

F = IsolatedFault
SEEDS = (None, 3, 7)  # the datasheet axis, two drawn off it (mass, beta, k_q, C_tm, b)


@pytest.fixture(scope="module")
def cfg() -> ServiceConfig:
    return load_service_config(None)


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return dataclasses.replace(load_scenario("healthy"), duration_s=8.0)


def _plant(seed: int | None, **truth: float) -> PlantOverrides:
    base = draw_plant(seed) if seed is not None else PlantOverrides()
    return dataclasses.replace(base, **truth)


@pytest.fixture(autouse=True)
def _quiet(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.ERROR)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("suspected", [F.INTERNAL_LEAKAGE, F.VALVE_GAIN_LOSS,
                                       F.CONTAMINATION_AIR, F.POSITION_SENSOR_DRIFT, F.UNKNOWN])
def test_a_healthy_axis_is_found_as_commissioned(cfg: ServiceConfig, scenario: Scenario,
                                                 seed: int | None,
                                                 suspected: IsolatedFault) -> None:
    run = force_test(scenario, cfg, suspected, _plant(seed))
    assert run.report is not None
    assert run.report.outcome is State.NOT_CONFIRMED, run.report.reason


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize(("truth", "fault"), [
    ({"external_leakage_1_m3_per_s_pa": 1e-12}, F.EXTERNAL_LEAKAGE_1),
    ({"external_leakage_2_m3_per_s_pa": 1e-12}, F.EXTERNAL_LEAKAGE_2)])
def test_the_null_hold_tells_external_from_internal_leakage(
        cfg: ServiceConfig, scenario: Scenario, seed: int | None, truth: dict[str, float],
        fault: IsolatedFault) -> None:
    """Suspected as itself it is confirmed; suspected as internal leakage it is never
    confirmed as internal (re-isolated as the external path, or undecided)."""
    own = force_test(scenario, cfg, fault, _plant(seed, **truth)).report
    assert own is not None and own.outcome is State.CONFIRMED, own.reason
    other = force_test(scenario, cfg, F.INTERNAL_LEAKAGE, _plant(seed, **truth)).report
    assert (other is not None and other.verdict is not F.INTERNAL_LEAKAGE) or (
        other.outcome is not State.CONFIRMED), other.reason
    assert other.outcome is not State.CONFIRMED or other.verdict is fault


@pytest.mark.parametrize("seed", SEEDS)
def test_the_pressure_step_confirms_water(cfg: ServiceConfig, scenario: Scenario,
                                          seed: int | None) -> None:
    beta = (draw_plant(seed).bulk_modulus_pa if seed is not None else None) or 2.0e8
    run = force_test(scenario, cfg, F.CONTAMINATION_WATER,
                     _plant(seed, bulk_modulus_pa=2 * beta))
    assert run.report is not None
    assert run.report.outcome is State.CONFIRMED, run.report.reason
    assert run.report.verdict is F.CONTAMINATION_WATER


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("truth", [{"bulk_modulus_pa": 0.3}, {"bulk_modulus_pa": 2.0},
                                   {"flow_gain_factor": 0.6}])
def test_the_pressure_step_never_reisolates_within_air_water_and_flow_gain(
        cfg: ServiceConfig, scenario: Scenario, seed: int | None,
        truth: dict[str, float]) -> None:
    """A soft oil's step has been seen to fit as a stiffer oil with a lost flow: within
    the three the test confirms the suspicion or stays undecided, and it never confirms
    air where there is none."""
    base = draw_plant(seed) if seed is not None else PlantOverrides()
    key, factor = next(iter(truth.items()))
    own = getattr(base, key) or (2.0e8 if key == "bulk_modulus_pa" else 1.0)
    run = force_test(scenario, cfg, F.CONTAMINATION_AIR,
                     dataclasses.replace(base, **{key: factor * own}))
    assert run.report is not None
    assert run.report.outcome is not State.REISOLATED, run.report.reason
    if key != "bulk_modulus_pa" or factor > 1.0:
        assert run.report.outcome is not State.CONFIRMED, run.report.reason


@pytest.mark.parametrize("seed", SEEDS)
def test_the_flow_step_finds_a_lost_flow_gain(cfg: ServiceConfig, scenario: Scenario,
                                              seed: int | None) -> None:
    """Started at three points of the sine (the axis stops where the reference slows to
    rest): the flow step never names another fault; it confirms the loss, at its size,
    where the flow gain and the compliance fitted together leave the compliance in its
    set, and is inconclusive where they do not (a stiff oil and a lost flow look alike
    there: measured, 5 of 15 starts confirmed on these axes; docs/fdi.md)."""
    confirmed = 0
    for at_s in (4.0, 5.0, 5.5):
        run = force_test(scenario, cfg, F.VALVE_GAIN_LOSS, _plant(seed, flow_gain_factor=0.6),
                         at_s=at_s)
        r = run.report
        assert r is not None and r.kind is StandstillTest.FLOW_STEP
        assert r.outcome in (State.CONFIRMED, State.INCONCLUSIVE), (at_s, r.reason)
        if r.outcome is State.CONFIRMED:
            confirmed += 1
            assert 0.5 <= r.size <= 0.75  # the factor against the axis's own (0.6 x k_q)
        else:
            assert "compliance" in r.reason
        assert -0.55 <= r.estimates["flow_gain_size"] <= -0.25, at_s  # the loss, fitted
    assert confirmed >= 1


@pytest.mark.parametrize("seed", SEEDS)
def test_a_test_never_moves_the_axis_beyond_its_limit(cfg: ServiceConfig, scenario: Scenario,
                                                      seed: int | None) -> None:
    """A severe internal leakage runs the rod at null (12 mm/s and more on a single-rod
    cylinder): the test ends at its motion budget."""
    limit = cfg.fdi.tests.max_motion_m
    run = force_test(scenario, cfg, F.INTERNAL_LEAKAGE,
                     _plant(seed, internal_leakage_m3_per_s_pa=2e-11))
    assert run.report is not None
    assert run.report.motion_m <= limit
    assert run.true_motion_m <= limit + 1e-4  # the reading's noise and the stop's overshoot


def test_a_lost_frame_abandons_the_test(cfg: ServiceConfig, scenario: Scenario) -> None:
    run = force_test(scenario, cfg, F.INTERNAL_LEAKAGE, lose_frame_after_s=0.5)
    assert run.report is not None and run.report.outcome is State.ABORTED
    assert "lost frame" in run.report.reason
    assert run.pipeline.active_tests is not None and not run.pipeline.active_tests.busy


def test_a_withdrawn_permission_abandons_the_test(cfg: ServiceConfig, scenario: Scenario) -> None:
    """The permission taken back mid-test (the machine needs the axis)."""
    run = force_test(scenario, cfg, F.INTERNAL_LEAKAGE, withdraw_after_s=0.5)
    assert run.report is not None and run.report.outcome is State.ABORTED
    assert "permission" in run.report.reason


def test_two_detectors_agreeing_confirm_an_isolation() -> None:
    d = Decision(3.0)
    d.detect(1.0, Detector.COMPONENT, F.INTERNAL_LEAKAGE)
    d.isolate(1.0, F.INTERNAL_LEAKAGE, 1e-12)
    assert d.status.confidence < 1.0
    d.detect(1.1, Detector.OBSERVER, F.INTERNAL_LEAKAGE)
    d.isolate(1.1, F.INTERNAL_LEAKAGE, 1e-12)
    assert d.status.confidence == 1.0


def test_a_frozen_reading_needs_no_test() -> None:
    d = Decision(3.0)
    d.detect(1.0, Detector.STUCK, F.P1_SENSOR_STUCK)
    d.isolate(1.0, F.P1_SENSOR_STUCK, 2e6)
    assert d.status.confidence == 1.0


def test_a_test_reisolates_and_the_decision_follows() -> None:
    d = Decision(3.0)
    d.detect(1.0, Detector.COMPONENT, F.CONTAMINATION_AIR)
    d.isolate(1.0, F.CONTAMINATION_AIR, 6e7)
    d.reisolate(2.0, F.VALVE_GAIN_LOSS, 0.6)
    s = d.status
    assert (s.isolated, s.detected_class, s.confidence, s.detection_time_s) == (
        F.VALVE_GAIN_LOSS, DetectedClass.VALVE, 1.0, 1.0)


def test_confirmed_only_accommodation_waits_for_a_confirmation(cfg: ServiceConfig) -> None:
    """With ``accommodation.confirmed_only`` and no test, an internal leakage isolated by
    the component test alone is reported, not compensated; with the test (the shipped
    config) it is compensated once the test confirms it; under the seed's policy at once."""
    from ehfdi.harness import run_closed_loop

    assert cfg.accommodation.confirmed_only and cfg.fdi.active_tests == "on_detection"
    no_test = dataclasses.replace(cfg, fdi=dataclasses.replace(cfg.fdi, active_tests="never"))
    run = run_closed_loop(load_scenario("L1"), no_test)
    kinds = [e.kind for _, e in run.events]
    assert "isolation" in kinds and "accommodation_on" not in kinds
    tested = run_closed_loop(load_scenario("L1"), cfg)
    times = {e.kind: t for t, e in reversed(tested.events)}  # (the first of each kind)
    assert times["active_test"] <= times["accommodation_on"]
    seed = run_closed_loop(load_scenario("L1"), seed_policy(cfg))
    first = {e.kind: t for t, e in reversed(seed.events)}
    assert "active_test" not in first and first["accommodation_on"] < times["accommodation_on"]
