"""The supply pressure: the optional SUPPLY_DATA reading, the set that bounds it when it is
absent, and what the models and the batch-LS bias bounds make of both (docs/fdi.md,
"Supply pressure")."""

import dataclasses
import math

import numpy as np
import pytest

from dbc.codec import Codec
from dbc.frame import ReceivedFrame
from dbc.messages import SensorData, SupplyData
from service.config import ServiceConfig
from service.dbc_device import DbcDevice
from service.device import Measurement
from service.fdi import bls, regressors
from service.model import MIN_DROP_PA, supply_land_error
from service.node import ServiceNode
from service.pipeline import Pipeline
from service.supply import SupplySet

CODEC = Codec()


def test_the_set_and_a_reading(cfg: ServiceConfig) -> None:
    s = SupplySet.of(cfg)
    r = cfg.realism
    absent = s.unmeasured()
    assert not absent.measured and absent.pressure_pa == cfg.model.supply_pressure_pa
    assert absent.low_pa == r.supply_pressure_pa.min - r.supply_ripple_pa.max
    assert absent.high_pa == r.supply_pressure_pa.max + r.supply_ripple_pa.max
    assert absent.droop_pa_per_m3_per_s > 0.0 and absent.offset_pa == pytest.approx(0.35e6)
    read = s.measured(6.8e6)
    assert read.measured and read.pressure_pa == 6.8e6 and read.droop_pa_per_m3_per_s == 0.0
    # the residuals bound twice the ripple and 4 sigma of the noise at its largest scale;
    # the estimates no systematic offset (zero-mean reading error)
    e = 2 * r.supply_ripple_pa.max + 4 * r.pressure_noise_std_pa * r.noise_scale.max
    assert read.high_pa - read.pressure_pa == pytest.approx(e) and read.offset_pa == 0.0
    assert s.plausible(6.8e6) and s.plausible(6.2e6)
    assert not s.plausible(3.0e6) and not s.plausible(9.0e6)


def test_supply_land_error_is_the_largest_over_the_interval() -> None:
    """Brute force over the interval: the bound is attained at one of its ends (sqrt is
    monotone), for pressures far from and close to the supply."""
    for p in (1e6, 4e6, 6.5e6, 7.2e6):
        s = math.sqrt(max(7.0e6 - p, MIN_DROP_PA))
        bound = supply_land_error(p, s, 6.6e6, 7.4e6, 2e5)
        grid = np.linspace(6.6e6 - 2e5, 7.4e6, 2001)
        brute = np.max(np.abs(np.sqrt(np.maximum(grid - p, MIN_DROP_PA)) - s))
        assert bound == pytest.approx(brute, rel=1e-12)


def test_pipeline_uses_a_reading_until_it_times_out(cfg: ServiceConfig) -> None:
    pipe = Pipeline(cfg)
    m = Measurement(0.0, 2.5e6, 2.5e6)
    assert not pipe.supply_in_force.measured
    pipe.step(0.0, m)
    pipe.set_supply_pressure(0.0, 6.8e6)
    assert pipe.supply_in_force.measured and pipe.model.ps == 6.8e6
    assert pipe.arc is not None and pipe.arc._consts[9] == 6.8e6
    assert pipe.monitor is not None and pipe.monitor.supply_measured
    assert pipe.monitor.builder.consts[4] == 6.8e6
    t = 0.0
    while t < cfg.runtime.supply_timeout_s:  # no newer reading: still in force
        t += cfg.runtime.period_s
        pipe.step(t, m)
        assert pipe.supply_in_force.measured
    pipe.step(t + 2 * cfg.runtime.period_s, m)  # past the timeout: the set again
    assert not pipe.supply_in_force.measured and pipe.model.ps == cfg.model.supply_pressure_pa
    assert not pipe.monitor.supply_measured
    pipe.set_supply_pressure(t, 2.0e6)  # not a supply pressure of this axis: ignored
    assert not pipe.supply_in_force.measured


def test_service_node_takes_the_reading_from_supply_data(cfg: ServiceConfig) -> None:
    node = ServiceNode(Pipeline(cfg), cfg, CODEC, DbcDevice(CODEC, cfg.runtime))
    frames = node.handle(ReceivedFrame(0.0, *CODEC.encode(SensorData(0, 4, 0.0, 2.5e6, 2.5e6))))
    assert frames  # the sample is answered
    assert node.handle(ReceivedFrame(0.0005, *CODEC.encode(SupplyData(0, 6.9e6)))) == []
    assert node.pipeline.supply_in_force.measured
    assert node.pipeline.supply_in_force.pressure_pa == 6.9e6
    assert node.rejected.counter == 0 and node.rejected.crc == 0


def test_a_log_dbc_without_supply_data_still_decodes_samples(cfg: ServiceConfig) -> None:
    text = CODEC.dbc_text
    start = text.index("BO_ 641 SUPPLY_DATA")
    end = text.index("\n\n", start)
    old = Codec.from_dbc_text(text[:start] + text[end + 2:])
    assert not old.has_message("SUPPLY_DATA")
    node = ServiceNode(Pipeline(cfg), cfg, old, DbcDevice(old, cfg.runtime))
    assert node.handle(ReceivedFrame(0.0, *old.encode(SensorData(0, 4, 0.0, 2.5e6, 2.5e6))))


def test_bias_bound_covers_a_supply_offset_and_droop() -> None:
    """Synthetic windows of the chambers' and the leakage fits: the equation error is a
    supply offset and droop inside their sets (z = Phi theta + dPs S + D Q S); the estimate
    moves by at most the reported bias bound, and by nearly all of it at the set's corner
    (the bound is the exact linear response, not a loose one)."""
    rng = np.random.default_rng(7)
    n = 300
    rows = np.zeros((n, regressors.N_COLS))
    t = np.arange(n) * 1e-3
    xv = 0.4 * np.sin(2 * np.pi * 2.0 * t) + 0.05 * rng.standard_normal(n)
    theta = {"beta": 1.0, "q": 0.98, "leak": 0.3}
    c = regressors
    rows[:, c.C_QA] = bls.REF[c.C_QA] * xv * (1.0 + 0.3 * np.cos(2 * np.pi * 1.3 * t))
    rows[:, c.C_IA] = bls.REF[c.C_IA] * (1.0 + 0.5 * np.sin(2 * np.pi * 0.7 * t))
    rows[:, c.C_E1A] = bls.REF[c.C_E1A] * (1.0 + 0.4 * np.cos(2 * np.pi * 0.9 * t))
    rows[:, c.C_E2A] = bls.REF[c.C_E2A] * (1.0 + 0.2 * np.sin(2 * np.pi * 1.7 * t))
    rows[:, c.C_SA] = 1e-6 * xv / (1.0 + 0.5 * np.sin(2 * np.pi * 0.5 * t))
    rows[:, c.C_DA] = 1e-10 * xv * np.abs(xv)
    rows[:, c.C_BB1] = bls.REF[c.C_BB1] * np.sin(2 * np.pi * 2.0 * t + 0.3)
    rows[:, c.C_QB1] = bls.REF[c.C_QB1] * (xv + 0.2 * np.sin(2 * np.pi * 5.0 * t))
    rows[:, c.C_BB2] = -0.6 * rows[:, c.C_BB1]
    rows[:, c.C_QB2] = bls.REF[c.C_QB2] * (-xv + 0.1 * np.cos(2 * np.pi * 4.0 * t))
    rows[:, c.C_S1] = 1e-6 * np.maximum(xv, 0.0)
    rows[:, c.C_S2] = -1e-6 * np.minimum(xv, 0.0)
    rows[:, c.C_D1] = 1e-10 * np.maximum(xv, 0.0) ** 2
    rows[:, c.C_D2] = 1e-10 * np.minimum(xv, 0.0) ** 2
    offset, droop = 3.5e5, 2.0e9

    def fit(off: float, dr: float) -> tuple[np.ndarray, np.ndarray]:
        r = rows.copy()
        r[:, c.C_ZA] = (theta["q"] * r[:, c.C_QA] + theta["leak"] * r[:, c.C_IA]
                        + off * r[:, c.C_SA] + dr * r[:, c.C_DA])
        r[:, c.C_ZB1] = (theta["beta"] * r[:, c.C_BB1] + theta["q"] * r[:, c.C_QB1]
                         + off * r[:, c.C_S1] + dr * r[:, c.C_D1])
        r[:, c.C_ZB2] = (theta["beta"] * r[:, c.C_BB2] + theta["q"] * r[:, c.C_QB2]
                         + off * r[:, c.C_S2] + dr * r[:, c.C_D2])
        w = bls.WindowedLeastSquares(n, n, 50, {"leak": 0.0, "chambers": 0.0, "force": 1e300},
                                     1.0, (4.91e-4, 2.9e-4))
        w.set_supply_error(offset, droop)
        res = None
        for k in range(n):
            res = w.push(r[k], k * 1e-3) or res
        assert res is not None
        leak, ch = res.leak["I"], res.chambers
        errors = np.abs((leak.theta[0] - theta["q"], leak.theta[1] - theta["leak"],
                         ch.theta[0] - theta["beta"], ch.theta[1] - theta["q"]))
        return errors, np.array((*leak.bias, *ch.bias))

    worst = np.zeros(4)
    for off, dr in ((offset, droop), (-offset, droop), (offset, 0.0), (-offset, 0.0),
                    (0.3 * offset, 0.5 * droop)):
        errors, bounds = fit(off, dr)
        assert np.all(errors <= bounds * (1 + 1e-9) + 1e-12), (off, dr, errors, bounds)
        worst = np.maximum(worst, errors)
    # attained at the worst corner of the set, for each estimate
    np.testing.assert_allclose(worst, bounds, rtol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("supply_sensor", [True, False])
def test_supply_corner_raises_no_alarm(cfg: ServiceConfig, supply_sensor: bool) -> None:
    """The lowest set point with the largest droop (and the highest set point), measured or
    bounded: no alarm on a healthy axis, and tracking as on the nominal supply."""
    from ehfdi.harness import run_closed_loop
    from ehfdi.scenario import load_scenario
    from sim_node.params import PlantOverrides

    r, m = cfg.realism, cfg.model
    rated = m.flow_gain_m3_per_s_sqrt_pa.nominal * math.sqrt(m.rated_pressure_drop_pa)
    for plant in (PlantOverrides(supply_pressure_pa=r.supply_pressure_pa.min,
                                 supply_droop_pa_per_m3_per_s=r.supply_droop_at_rated_flow_pa.max
                                 / rated),
                  PlantOverrides(supply_pressure_pa=r.supply_pressure_pa.max)):
        sc = dataclasses.replace(load_scenario("healthy"), duration_s=12.0, plant=plant,
                                 supply_sensor=supply_sensor)
        run = run_closed_loop(sc, cfg)
        assert run.events == (), run.events
        # measured: 0.042-0.043 mm, as on the nominal supply; bound 1.5x
        assert run.rms(2.0) < 1.5 * 0.043e-3
