"""Fault accommodation: the compensating control restores tracking after L1 and C1 and
hands over without a command jump."""

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
import pytest

from service.config import ServiceConfig, load_service_config
from sim_node.harness import run_closed_loop
from sim_node.scenario import Scenario, load_scenario

if TYPE_CHECKING:
    from service.fdi.monitor import FdiStatus
    from service.pipeline import Pipeline


@pytest.fixture(scope="module")
def cfg() -> ServiceConfig:
    return load_service_config()


# Reduction by accommodation on the nominal plant. C1: the nominal ARC alone already holds
# C1 to about 2.2x the healthy RMS (its theta_beta/theta_q cannot leave the healthy set but
# its robust terms cope), so the reduction there is bounded by ~2.2; the Monte Carlo
# median is 2.0x (README), this seed gives 1.8x.
@pytest.mark.parametrize(("fault", "reduction"), [("L1", 2.0), ("L2", 2.0), ("C1", 1.5)])
def test_accommodation_restores_tracking(cfg: ServiceConfig, fault: str, reduction: float) -> None:
    sc = dataclasses.replace(load_scenario(fault), duration_s=14.0)
    on = run_closed_loop(sc, cfg)
    off = run_closed_loop(sc, dataclasses.replace(
        cfg, accommodation=dataclasses.replace(cfg.accommodation, enabled=False)))
    healthy = run_closed_loop(dataclasses.replace(sc, faults=()), cfg)
    assert on.rms(10.0) <= 1.5 * healthy.rms(10.0)
    assert off.rms(10.0) >= reduction * on.rms(10.0), (off.rms(10.0), on.rms(10.0))
    assert not on.saturated[9000:].any()
    # hand-over: during the ramp the compensation adds no command step beyond the sample-to-
    # sample motion of the compensated loop right after it (a softer fluid needs a larger
    # command per unit alpha3, so that motion is itself larger than the healthy one)
    assert on.accommodation_started_s is not None
    k0 = round(on.accommodation_started_s / 1e-3)
    ramp = round(cfg.accommodation.ramp_s / 1e-3)
    du_ramp = np.max(np.abs(np.diff(on.command[k0 - 1:k0 + ramp])))
    du_after = np.max(np.abs(np.diff(on.command[k0 + ramp:k0 + 2 * ramp])))
    du_before = np.max(np.abs(np.diff(off.command[k0 - ramp:k0])))
    assert du_ramp <= max(du_after, du_before) + 0.02, (du_ramp, du_after, du_before)


def test_leakage_beyond_the_tolerable_size_stops_and_holds(cfg: ServiceConfig) -> None:
    from dbc.codec import FaultKind, IsolatedFault
    from service.pipeline import Measurement, Pipeline
    from sim_node.faults import FaultSpec, ScheduledFault
    from sim_node.params import load_plant
    from sim_node.simulator import Simulator

    sim = Simulator(load_plant(), 2, (ScheduledFault(FaultSpec(FaultKind.INTERNAL_LEAKAGE, 1e-10), 3.0),))
    pipe = Pipeline(cfg)
    pending = 0.0
    xs, us = [], []
    for _ in range(8000):
        r = sim.measure()
        res = pipe.step(sim.t_s, Measurement(r.position_m, r.p1_pa, r.p2_pa))
        sim.step(pending)
        pending = res.command
        xs.append(sim.state.position_m)
        us.append(res.command)
    # a leak of 1e-10 passes most of the valve's rated flow: the service must give up the
    # trajectory (safe stop, reported) and stay bounded; holding exactly is not possible.
    # The axis hardly moves, so the windows lack excitation and the leakage path is never
    # decided: the stop comes from the isolation timeout, never from an air isolation
    assert pipe.safe_stop_position_m is not None
    status = pipe.monitor.status(cfg.fdi.variant) if pipe.monitor is not None else None
    assert status is not None and status.detection_time_s is not None
    assert status.isolated in (IsolatedFault.UNKNOWN, IsolatedFault.INTERNAL_LEAKAGE)
    assert np.all(np.abs(np.array(xs)) < 0.101)  # within the stroke (end stops)
    assert np.all(np.isfinite(us)) and max(abs(u) for u in us) <= 1.0


def _run(cfg: ServiceConfig, sc: Scenario) -> tuple["Pipeline", "FdiStatus", np.ndarray, bool]:
    """Closed loop without a bus: the pipeline as it ended, its last fault status, the true
    tracking error per sample and whether it ever accommodated."""
    run = run_closed_loop(sc, cfg)
    pipe = run.pipeline
    assert pipe is not None and pipe.monitor is not None
    return (pipe, pipe.monitor.status(cfg.fdi.variant), run.error_m,
            run.accommodation_started_s is not None)


def test_cleared_leakage_is_withdrawn_without_retrip(cfg: ServiceConfig) -> None:
    sc = load_scenario("L1")
    sc = dataclasses.replace(sc, duration_s=18.0,
                             faults=(dataclasses.replace(sc.faults[0], clear_s=12.0),))
    pipe, fault, err, accommodated = _run(cfg, sc)
    assert accommodated and pipe.accommodating is None and pipe.arc is not None
    assert pipe.arc.compensation is None  # withdrawn
    assert fault.detection_time_s is None  # no re-trip
    e = err[15000:]
    assert np.sqrt(np.mean(e * e)) < 0.05e-3


@pytest.mark.parametrize("seed", [1, 20])
def test_cleared_pressure_bias_is_withdrawn(cfg: ServiceConfig, seed: int) -> None:
    """S1 removed at 12 s: the opposite step on P1 withdraws the correction, no new alarm,
    and tracking is back to healthy (seed 20 is the draw whose estimates once burst)."""
    from sim_node.evaluation import draw_plant

    sc = load_scenario("S1")
    sc = dataclasses.replace(sc, duration_s=16.0, seed=seed, plant=draw_plant(seed),
                             faults=(dataclasses.replace(sc.faults[0], clear_s=12.0),))
    pipe, fault, err, corrected = _run(cfg, sc)
    assert corrected and pipe.accommodating is None
    assert fault.detection_time_s is None  # no re-trip
    e = err[13000:]
    assert np.sqrt(np.mean(e * e)) < 0.04e-3
