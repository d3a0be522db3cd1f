"""Fault accommodation: the compensating control restores tracking after L1 and C1 and
hands over without a command jump."""

import dataclasses

import numpy as np
import pytest

from service.config import ServiceConfig, load_service_config
from sim_node.harness import run_closed_loop
from sim_node.scenario import load_scenario


@pytest.fixture(scope="module")
def cfg() -> ServiceConfig:
    return load_service_config()


@pytest.mark.parametrize("fault", ["L1", "C1"])
def test_accommodation_restores_tracking(cfg: ServiceConfig, fault: str) -> None:
    sc = dataclasses.replace(load_scenario(fault), duration_s=14.0)
    on = run_closed_loop(sc, cfg)
    off = run_closed_loop(sc, dataclasses.replace(
        cfg, accommodation=dataclasses.replace(cfg.accommodation, enabled=False)))
    healthy = run_closed_loop(dataclasses.replace(sc, faults=()), cfg)
    assert on.rms(10.0) <= 1.5 * healthy.rms(10.0)
    assert off.rms(10.0) >= 2.0 * on.rms(10.0)
    assert not on.saturated[9000:].any()
    # hand-over (isolation at about 8.15-8.25 s, 0.3 s ramp): the compensation adds no
    # command step beyond what the faulty loop does without it in the same window
    du_on = np.max(np.abs(np.diff(on.command[8100:8700])))
    du_off = np.max(np.abs(np.diff(off.command[8100:8700])))
    assert du_on <= 2.0 * du_off + 0.02


def test_leakage_beyond_the_tolerable_size_stops_and_holds(cfg: ServiceConfig) -> None:
    from dbc.codec import FaultKind
    from service.pipeline import Measurement, Pipeline
    from sim_node.faults import FaultSpec, ScheduledFault
    from sim_node.params import load_plant
    from sim_node.simulator import Simulator

    sim = Simulator(load_plant(), 2, (ScheduledFault(FaultSpec(FaultKind.INTERNAL_LEAKAGE, 1e-10), 3.0),))
    pipe = Pipeline(cfg)
    pending = 0.0
    xs, us = [], []
    for _ in range(6000):
        r = sim.measure()
        res = pipe.step(sim.t_s, Measurement(r.position_m, r.p1_pa, r.p2_pa))
        sim.step(pending)
        pending = res.command
        xs.append(sim.state.position_m)
        us.append(res.command)
    # a leak of 1e-10 passes most of the valve's rated flow: the service must give up the
    # trajectory (safe stop, reported) and stay bounded; holding exactly is not possible
    assert pipe.safe_stop_position_m is not None
    assert np.all(np.abs(np.array(xs)) < 0.101)  # within the stroke (end stops)
    assert np.all(np.isfinite(us)) and max(abs(u) for u in us) <= 1.0


def test_cleared_leakage_is_withdrawn_without_retrip(cfg: ServiceConfig) -> None:
    from service.pipeline import Measurement, Pipeline
    from sim_node.params import load_plant
    from sim_node.simulator import Simulator

    sc = load_scenario("L1")
    sc = dataclasses.replace(sc, duration_s=18.0,
                             faults=(dataclasses.replace(sc.faults[0], clear_s=12.0),))
    sim = Simulator(load_plant(), sc.seed, sc.schedule())
    pipe = Pipeline(dataclasses.replace(cfg, trajectory=sc.trajectory))
    pending, err, accommodated = 0.0, [], False
    for _ in range(18000):
        st = sim.state
        r = sim.measure()
        res = pipe.step(sim.t_s, Measurement(r.position_m, r.p1_pa, r.p2_pa))
        err.append(st.position_m - res.reference_m)
        accommodated |= pipe.accommodating is not None
        sim.step(pending)
        pending = res.command
    assert accommodated and pipe.accommodating is None and pipe.arc is not None
    assert pipe.arc.compensation is None  # withdrawn
    assert res.fault is not None and res.fault.detection_time_s is None  # no re-trip
    e = np.array(err[15000:])
    assert np.sqrt(np.mean(e * e)) < 0.05e-3
