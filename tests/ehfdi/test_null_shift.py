"""The valve null shift end to end: the simulator's lands meter from the moved null, the
service estimates the null from the command at rest (service/fdi/null_shift.py), isolates
it, and offsets the command (service/accommodation/null_offset.py)."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import brentq

from dbc.messages import IsolatedFault
from ehfdi.harness import run_closed_loop
from ehfdi.scenario import load_scenario
from service.config import ServiceConfig
from service.events import EventKind
from service.fdi.null_shift import NullShiftCheck
from sim_node import params
from sim_node.params import load_plant, to_array
from sim_node.plant import valve_flows_at


@pytest.mark.parametrize("seed", range(20))
def test_rest_estimate_inverts_the_plants_valve(cfg: ServiceConfig, seed: int) -> None:
    """At rest the simulator's valve delivers what leaks out of chamber 1: the command that
    does it, fed to the service's estimate, gives the null back (the plant's own valve
    equation, solved numerically, against the service's closed form)."""
    rng = np.random.default_rng(seed)
    m = cfg.model
    p = to_array(load_plant())
    p[params.I_KQ1] = p[params.I_KQ2] = m.flow_gain_m3_per_s_sqrt_pa.nominal
    p[params.I_PS], p[params.I_PR] = m.supply_pressure_pa, m.return_pressure_pa
    null = float(rng.uniform(-0.1, 0.1))
    p1, p2 = (float(v) for v in rng.uniform(0.5e6, 6.5e6, 2))
    needed = (m.internal_leakage_m3_per_s_pa.nominal * (p1 - p2)
              + m.external_leakage_1_m3_per_s_pa.nominal * (p1 - m.return_pressure_pa))

    def excess(u: float) -> float:
        return float(valve_flows_at(u - null, p1, p2, p[params.I_PS], p)[0]) - needed

    u = brentq(excess, -0.5, 0.5, xtol=1e-14)
    check = NullShiftCheck(cfg.fdi.null_shift, m, cfg.runtime.period_s)
    estimate, bound = check.estimate(u, p1, p2)
    # the plant regularises sqrt(dP) at small drops (eq. P6): 1e-6 of the stroke here
    assert estimate == pytest.approx(null, abs=1e-6)
    assert bound >= cfg.fdi.null_shift.healthy_null_offset


def test_confirmed_after_persistent_rest_windows(cfg: ServiceConfig) -> None:
    nc = cfg.fdi.null_shift
    check = NullShiftCheck(nc, cfg.model, cfg.runtime.period_s)
    window = check.window
    u_beyond = 3 * nc.healthy_null_offset

    def windows(count: int, u: float, span_m: float) -> list[float | None]:
        out = []
        for _ in range(count):
            for k in range(window):
                out.append(check.update(0.01 + span_m * (k % 2), 3e6, 3e6, u))
        return [v for v in out if v is not None]

    assert windows(5, u_beyond, 2 * nc.null_rest_band_m) == []  # moving: no rest window
    assert windows(nc.null_persistence_windows - 1, u_beyond, 0.0) == []
    assert windows(1, 0.0, 0.0) == []  # a healthy window breaks the run
    confirmed = windows(nc.null_persistence_windows, u_beyond, 0.0)
    assert confirmed == [pytest.approx(u_beyond, rel=1e-6)]


def test_null_shift_detected_isolated_and_accommodated(cfg: ServiceConfig) -> None:
    scenario = load_scenario("N1")
    onset = scenario.faults[0].onset_s
    runs = {on: run_closed_loop(scenario, replace(cfg, accommodation=replace(
        cfg.accommodation, enabled=on))) for on in (True, False)}
    on = runs[True]
    isolations = [(t, e) for t, e in on.events if e.kind is EventKind.ISOLATION]
    assert isolations, "never isolated"
    t_iso, first = isolations[0]
    assert first.detail == IsolatedFault.VALVE_NULL_SHIFT.name
    assert onset < t_iso < onset + 3.0
    assert first.value == pytest.approx(0.03, rel=0.1)  # the catalogue's N1
    assert on.accommodation_started_s is not None
    assert on.pipeline is not None and on.pipeline.safe_stop_position_m is None
    settled = t_iso + 1.0
    # the offset command restores the healthy tracking; without it the axis stays off
    assert on.rms(settled) < 2.0 * on.rms(2.0, onset)
    assert on.rms(settled) < 0.2 * runs[False].rms(settled)


def test_healthy_moves_raise_no_null_shift(cfg: ServiceConfig) -> None:
    run = run_closed_loop(replace(load_scenario("N1"), faults=()), cfg)
    assert not [e for _, e in run.events if e.kind is EventKind.DETECTION]
    assert run.pipeline is not None and run.pipeline.monitor is not None
    last = run.pipeline.monitor.null_shift.last
    assert last is not None and abs(last[0]) < 0.5 * last[1]
