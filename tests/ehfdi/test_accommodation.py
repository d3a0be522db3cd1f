"""Fault accommodation: the compensating control restores tracking after L1 and C1 and
hands over without a command jump."""

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
import pytest
from support import seed_policy

from ehfdi.harness import run_closed_loop
from ehfdi.scenario import Scenario, load_scenario
from service.config import ServiceConfig


@pytest.fixture(scope="module")
def cfg(cfg: ServiceConfig) -> ServiceConfig:
    """The shipped config with the seed's policy (``support.seed_policy``): these tests
    are of the accommodation's mechanics, not of when it acts."""
    return seed_policy(cfg)

if TYPE_CHECKING:
    from service.fdi.decision import FdiStatus
    from service.pipeline import Pipeline


# Reduction by accommodation on the nominal plant, measured with (margin-designed
# gains) over seeds 1-5 (this test: seed 1), RMS from 10 s: reduction off/on L1 2.99-8.15,
# L2 32-42, C1 2.27-3.04; ratio on / healthy twin L1 0.96-2.4 (seed 4: 2.4, the 1.5 goal
# is not met on every seed), L2 1.19-1.33, C1 1.17-1.33. Bounds: ratio <= 1.5 (the goal;
# seed 1 is 1.03 / 1.30 / 1.30); reductions 1.5x below the smallest measured: L1 2.0, L2
# 20, C1 1.5.
@pytest.mark.slow
@pytest.mark.parametrize(("fault", "reduction"), [("L1", 2.0), ("L2", 20.0), ("C1", 1.5)])
def test_accommodation_restores_tracking(cfg: ServiceConfig, fault: str, reduction: float) -> None:
    sc = dataclasses.replace(load_scenario(fault), duration_s=14.0)
    on = run_closed_loop(sc, cfg)
    off = run_closed_loop(sc, dataclasses.replace(
        cfg, accommodation=dataclasses.replace(cfg.accommodation, enabled=False)))
    healthy = run_closed_loop(dataclasses.replace(sc, faults=()), cfg)
    assert on.rms(10.0) <= 1.5 * healthy.rms(10.0), (on.rms(10.0), healthy.rms(10.0))
    assert off.rms(10.0) >= reduction * on.rms(10.0), (off.rms(10.0), on.rms(10.0))
    assert not on.saturated[9000:].any()
    # hand-over: during the ramp the compensation adds no command step beyond the sample-to-
    # sample motion of the compensated loop right after it (a softer fluid needs a larger
    # command per unit alpha3, so that motion is itself larger than the healthy one).
    # Measured du_ramp - max(du_after, du_before), seeds 1-5: L1 -0.005..+0.0035, L2
    # -0.006..+0.0026, C1 -0.056..-0.016; slack 0.006 (1.7x the largest excess; it was 0.02).
    # Without the leakage ramp L2's excess is +0.030 (seed 1); L1's compensation at the
    # hand-over is too small to show in this measure (-0.008..+0.005 with or without ramp)
    assert on.accommodation_started_s is not None
    k0 = round(on.accommodation_started_s / 1e-3)
    ramp = round(cfg.accommodation.ramp_s / 1e-3)
    du_ramp = np.max(np.abs(np.diff(on.command[k0 - 1:k0 + ramp])))
    du_after = np.max(np.abs(np.diff(on.command[k0 + ramp:k0 + 2 * ramp])))
    du_before = np.max(np.abs(np.diff(off.command[k0 - ramp:k0])))
    assert du_ramp <= max(du_after, du_before) + 0.006, (du_ramp, du_after, du_before)


def test_leakage_beyond_the_tolerable_size_stops_and_holds(cfg: ServiceConfig) -> None:
    from dbc.messages import FaultKind, IsolatedFault
    from service.device import Measurement
    from service.pipeline import Pipeline
    from sim_node.faults import FaultSpec, ScheduledFault
    from sim_node.params import load_plant
    from sim_node.simulator import Simulator

    sim = Simulator(load_plant(), 2, (ScheduledFault(FaultSpec(FaultKind.INTERNAL_LEAKAGE, 1e-10), 3.0),))
    pipe = Pipeline(cfg)
    pending = 0.0
    xs, us = [], []
    stop_s = None
    for _ in range(8000):
        r = sim.measure()
        res = pipe.step(sim.t_s, Measurement(r.position_m, r.p1_pa, r.p2_pa))
        if stop_s is None and pipe.safe_stop_position_m is not None:
            stop_s = sim.t_s
        sim.step(pending)
        pending = res.command
        xs.append(sim.state.position_m)
        us.append(res.command)
    # a leak of 1e-10 passes more than the valve's full flow (P2 -> P1 at ~1.6 MPa: 1.6e-4
    # m^3/s, the valve drains chamber 1 at 1.4e-4 fully open): the service must give up the
    # trajectory (safe stop, reported); holding is not possible. The axis hardly moves, so
    # the windows lack excitation and the leakage path is never decided: the stop comes from
    # the isolation timeout, never from an air isolation. Measured (seeds 2-6 alike):
    # detection 3.005 s, stop 6.006 s, the axis extends into the end stop at 5.8 s (x =
    # 0.1000 m, 99 mm from the held 0.94 mm) with the command at -1 throughout. (That the
    # position stayed within |x| < 0.101 m, checked before, was the end stops' doing.)
    assert pipe.safe_stop_position_m is not None and stop_s is not None
    status = pipe.monitor.status(cfg.fdi.variant) if pipe.monitor is not None else None
    assert status is not None and status.detection_time_s is not None
    assert status.isolated is IsolatedFault.UNKNOWN
    assert 3.0 <= status.detection_time_s <= 3.05
    assert stop_s == pytest.approx(status.detection_time_s + cfg.fdi.decision.isolation_timeout_s, abs=2e-3)
    assert np.all(np.isfinite(us))
    # after the stop it pushes towards the held position with all it has
    k = round(stop_s / 1e-3)
    off = np.array(xs[k:]) - pipe.safe_stop_position_m
    u = np.array(us[k:])
    far = np.abs(off) > 1e-3
    assert far.any() and np.all(np.sign(u[far]) == -np.sign(off[far]))


def _run(cfg: ServiceConfig, sc: Scenario) -> tuple["Pipeline", "FdiStatus", np.ndarray, bool]:
    """Closed loop without a bus: the pipeline as it ended, its last fault status, the true
    tracking error per sample and whether it ever accommodated."""
    run = run_closed_loop(sc, cfg)
    pipe = run.pipeline
    assert pipe is not None and pipe.monitor is not None
    return (pipe, pipe.monitor.status(cfg.fdi.variant), run.error_m,
            run.accommodation_started_s is not None)


@pytest.mark.slow
def test_cleared_leakage_is_withdrawn_without_retrip(cfg: ServiceConfig) -> None:
    sc = load_scenario("L1")
    sc = dataclasses.replace(sc, duration_s=18.0,
                             faults=(dataclasses.replace(sc.faults[0], clear_s=12.0),))
    pipe, fault, err, accommodated = _run(cfg, sc)
    assert accommodated and pipe.accommodating is None and pipe.arc is not None
    assert pipe.arc.compensation is None  # withdrawn
    assert fault.detection_time_s is None  # no re-trip
    e = err[15000:]
    # measured RMS from 15 s, seeds 1-5: 0.039-0.064 mm (1.18-1.37x the healthy twin's:
    # the adaptation is still settling after the withdrawal); bound 1.5x the largest
    assert np.sqrt(np.mean(e * e)) < 1.5 * 0.0642e-3


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 20])
def test_cleared_pressure_bias_is_withdrawn(cfg: ServiceConfig, seed: int) -> None:
    """S1 removed at 12 s: the opposite step on P1 withdraws the correction, no new alarm,
    and tracking is back to healthy (seed 20 is the draw whose estimates once burst)."""
    from ehfdi.evaluation import draw_plant

    sc = load_scenario("S1")
    sc = dataclasses.replace(sc, duration_s=16.0, seed=seed, plant=draw_plant(seed),
                             faults=(dataclasses.replace(sc.faults[0], clear_s=12.0),))
    pipe, fault, err, corrected = _run(cfg, sc)
    assert corrected and pipe.accommodating is None
    assert fault.detection_time_s is None  # no re-trip
    e = err[13000:]
    # measured RMS from 13 s: seed 1 0.0588 mm, seed 20 0.0434 mm (seeds 1-5, 20: 0.044-
    # 0.059 mm, within 0.2 % of the healthy twin's); bound 1.23x the largest
    assert np.sqrt(np.mean(e * e)) < 0.072e-3
