"""What the service does beyond the first fault (docs/accommodation.md, docs/controller.md):
a second fault of another class is reported, a limit cycle of the loop is detected and
ended without a fault alarm, a position correction never moves the axis further than its
cap, and a hypothesis that does not explain the data is withdrawn."""

import dataclasses
import math

import numpy as np
import pytest
from support import seed_policy

from dbc.messages import AccommodationState, IsolatedFault
from ehfdi.campaign.run import OSCILLATION_RMS, oscillation_rms
from ehfdi.harness import ClosedLoopRun, run_closed_loop
from ehfdi.scenario import ScenarioFault, load_scenario
from service.config import ServiceConfig
from service.device import Measurement
from service.events import EventKind
from service.fdi.decision import FdiStatus
from service.pipeline import Pipeline
from sim_node.params import PlantOverrides


@pytest.fixture(scope="module")
def cfg(cfg: ServiceConfig) -> ServiceConfig:
    """The shipped config with the seed's policy (``support.seed_policy``): these tests
    are of the accommodation's mechanics, not of when it acts."""
    return seed_policy(cfg)


def _kinds(run: ClosedLoopRun) -> list[tuple[str, str]]:
    return [(str(e.kind), e.detail) for _, e in run.events]


def _two_faults(cfg: ServiceConfig, first: str, second: str) -> ClosedLoopRun:
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=18.0,
                             faults=(ScenarioFault(id=first, onset_s=5.0),
                                     ScenarioFault(id=second, onset_s=12.0)))
    return run_closed_loop(sc, cfg)


LEAKAGES = frozenset({IsolatedFault.INTERNAL_LEAKAGE, IsolatedFault.EXTERNAL_LEAKAGE_1,
                      IsolatedFault.EXTERNAL_LEAKAGE_2})


# Measured (seed 1): L1 then S1, second isolated 21 ms after its onset, tracking from 12 s
# 0.087 mm (bound 1.5x); C1 then L1, isolated 0.9 s after, 0.148 mm (the leakage reported,
# not compensated beside the contamination's compensation; bound 1.5x). Beside an active
# air compensation the leakage is named EXTERNAL_LEAKAGE_1 since the derivative filter's
# exact discrete gain (INTERNAL_LEAKAGE before): with the bulk modulus already being
# compensated, the internal and the chamber-1 external path are not told apart (a known
# limit, docs/accommodation.md); the test asks for the leakage family.
@pytest.mark.slow
@pytest.mark.parametrize(("first", "second", "expected", "rms_bound_m"), [
    ("L1", "S1", frozenset({IsolatedFault.P1_SENSOR_BIAS}), 1.3e-4),
    ("C1", "L1", LEAKAGES, 2.2e-4),
])
def test_a_second_fault_of_another_class_is_reported(cfg: ServiceConfig, first: str, second: str,
                                                     expected: frozenset[IsolatedFault],
                                                     rms_bound_m: float) -> None:
    run = _two_faults(cfg, first, second)
    isolations = [(t, e.detail) for t, e in run.events if e.kind is EventKind.ISOLATION]
    assert len(isolations) == 2, run.events
    t2, name = isolations[1]
    assert name in {f.name for f in expected} and 12.0 <= t2 < 13.5, isolations
    assert ("safe_stop", "trajectory stopped, holding") not in _kinds(run)
    assert run.rms(12.0) < rms_bound_m


# The forced limit cycle: gains twice the shipped ones (k1 120, k2s 60) at the slow-spool,
# low-damping, lagging-sensor corner of the realism set (400 rad/s, 0.5, 1 ms). Without the
# watch the command oscillates at 0.67-0.69 RMS above 10 Hz in every 2 s window; with it,
# detected at 0.23 s, 0.058 after, no fault alarm.
@pytest.mark.slow
@pytest.mark.parametrize("watch", [True, False])
def test_a_limit_cycle_is_detected_and_ended_without_a_fault_alarm(cfg: ServiceConfig,
                                                                    watch: bool) -> None:
    hot = dataclasses.replace(
        cfg, arc=dataclasses.replace(cfg.arc, k1_per_s=120.0, k2s=60.0),
        oscillation=dataclasses.replace(cfg.oscillation, enabled=watch))
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=8.0, seed=5, plant=PlantOverrides(
        valve_natural_frequency_rad_per_s=400.0, valve_damping_ratio=0.5,
        pressure_sensor_lag_s=0.001))
    run = run_closed_loop(sc, hot)
    late = oscillation_rms(run.command[4000:])
    if not watch:  # the case is a real limit cycle
        assert late > OSCILLATION_RMS
        return
    kinds = [e.kind for _, e in run.events]
    assert kinds.count(EventKind.OSCILLATION) == 1 and EventKind.DETECTION not in kinds
    assert late < 0.5 * OSCILLATION_RMS and run.rms(4.0) < 1e-3


@pytest.mark.slow
def test_a_position_correction_stops_at_its_cap(cfg: ServiceConfig) -> None:
    """S3 (2 mm/s from 5 s) with a 4 mm limit: isolated, corrected, and when the correction
    passes the limit the axis is held and homing requested (FAULT_STATUS Accommodation
    HOMING_REQUIRED); the rate is still compensated, so the true axis does not walk on
    with the drifting reading."""
    cap = 0.004
    c = dataclasses.replace(cfg, accommodation=dataclasses.replace(
        cfg.accommodation, max_position_correction_m=cap))
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=12.0,
                             faults=(ScenarioFault(id="S3", onset_s=5.0),))
    run = run_closed_loop(sc, c)
    kinds = _kinds(run)
    assert ("accommodation_on", "POSITION_SENSOR_DRIFT") in kinds
    stop = next(t for t, e in run.events if e.kind is EventKind.SAFE_STOP)
    assert run.pipeline is not None
    acc = run.pipeline.accommodation
    assert acc.correction_capped and acc.correction is not None
    assert abs(acc.correction.rate) > 1e-3  # still compensating the rate
    last = Measurement(float(run.position_m[-1]), float(run.p1_pa[-1]), float(run.p2_pa[-1]))
    step = run.pipeline.step(float(run.t_s[-1]) + 1e-3, last)
    assert step.accommodation is AccommodationState.HOMING_REQUIRED
    k = round(stop / 1e-3)
    # held: the true axis moves by the rate's error only (2 mm/s uncorrected would be
    # 2 mm/s x the time since the stop)
    walked = abs(run.position_m[-1] - run.position_m[k + 300])
    assert walked < 0.25 * 2e-3 * (run.t_s[-1] - run.t_s[k + 300])
    assert np.all(np.abs(run.command[k:]) < 1.0)


def test_a_drift_isolated_beyond_the_cap_is_held_with_its_rate_compensated(
        cfg: ServiceConfig) -> None:
    """An offset already beyond the limit when the drift is isolated is never applied (it
    would move the axis by all of it at once): the axis is held where it is, homing
    requested, and only the rate compensated, so the true axis stays put while the reading
    drifts on (a frozen correction would walk with the reading: 2 mm/s)."""
    c = dataclasses.replace(cfg, accommodation=dataclasses.replace(
        cfg.accommodation, max_position_correction_m=0.001))
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=12.0,
                             faults=(ScenarioFault(id="S3", onset_s=5.0),))
    run = run_closed_loop(sc, c)
    kinds = _kinds(run)
    assert ("isolation", "POSITION_SENSOR_DRIFT") in kinds
    assert ("safe_stop", "trajectory stopped, holding") in kinds
    assert run.pipeline is not None
    acc = run.pipeline.accommodation
    assert acc.correction_capped and acc.correction is not None
    stop = next(t for t, e in run.events if e.kind is EventKind.SAFE_STOP)
    k = round(stop / 1e-3) + 300
    walked = abs(run.position_m[-1] - run.position_m[k])
    assert walked < 0.25 * 2e-3 * (run.t_s[-1] - run.t_s[k])


def test_a_hypothesis_that_makes_tracking_worse_is_withdrawn(cfg: ServiceConfig) -> None:
    """The accommodation check on a pipeline fed by hand: healthy tracking of 0.04 mm
    before the detection, then a leakage compensation under which the tracking is 0.5 mm:
    withdrawn at the end of the check window, reported UNKNOWN, the axis held."""
    pipe = Pipeline(cfg)
    acc, a = pipe.accommodation, cfg.accommodation
    t, dt = 0.0, cfg.runtime.period_s
    for k in range(5000):
        acc.step(t, FdiStatus(), 4e-5 * math.sin(k * 0.003) * math.sqrt(2.0))
        t += dt
    leak = FdiStatus(True, isolated=IsolatedFault.INTERNAL_LEAKAGE, size=5e-12,
                     detection_time_s=t, isolation_time_s=t)
    assert pipe.monitor is not None
    pipe.monitor.decision[cfg.fdi.variant].status = leak
    acc.step(t, leak, 4e-5)
    assert acc.active is IsolatedFault.INTERNAL_LEAKAGE
    started = t
    end = started + a.ramp_s + a.check_settle_s + a.check_window_s + 0.01
    while t < end and acc.active is not None:
        t += dt
        acc.step(t, pipe.monitor.status(cfg.fdi.variant), 5e-4)
    assert acc.active is None and acc.safe_stop_position_m is not None
    assert t == pytest.approx(end - 0.01, abs=2 * dt)
    assert pipe.monitor.status(cfg.fdi.variant).isolated is IsolatedFault.UNKNOWN
