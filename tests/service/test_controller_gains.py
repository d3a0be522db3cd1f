"""The ARC's gains designed for the identified axis (service/commissioning/controller_gains.py,
docs/controller_gains.md): the rule's pieces checked numerically, the designed gains stable
on the corners of the identified set where limit cycles start, and the commissioned
datasheet axis tracking better than with the shipped gains."""

import cmath
import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg

from ehfdi.campaign.run import OSCILLATION_RMS, oscillation_rms
from ehfdi.harness import run_closed_loop
from ehfdi.scenario import load_scenario
from service.commissioning.controller_gains import (
    GAIN_MARGIN,
    GainDesign,
    LoopSets,
    config_sets,
    design_for_valve,
    design_gains,
    frequency_for_phase,
    loop_frequency_rad_per_s,
    mass_scaled,
    phase_lag_rad,
    worst_phase,
)
from service.commissioning.identify import Valve, identify_valve
from service.config import Bounds, ServiceConfig
from service.trajectory import TrajectoryConfig
from sim_node.params import PlantOverrides

#: the fast sine of scripts/arc_margins.py (its corners are where limit cycles start)
FAST = TrajectoryConfig(kind="sine", amplitude_m=0.025, frequency_hz=1.5)


def _sets(lag_max_s: float = 0.001) -> LoopSets:
    return LoopSets(Bounds(628.0, 565.0, 691.0), Bounds(0.7, 0.63, 0.77),
                    Bounds(0.0, 0.0, lag_max_s), 0.001)


def test_phase_lag_is_the_argument_of_the_unmodelled_dynamics() -> None:
    """phi(w) = -arg of w_v^2/(s^2 + 2 zeta w_v s + w_v^2) e^(-sT) / (1 + tau s) at s = jw."""
    for w, wv, zeta, tau, delay in [(100.0, 400.0, 0.5, 0.0, 0.001), (300.0, 628.0, 0.7, 0.001, 0.001),
                                    (500.0, 566.0, 0.9, 0.0005, 0.0)]:
        s = 1j * w
        response = wv ** 2 / (s * s + 2 * zeta * wv * s + wv ** 2) / (1 + tau * s) * cmath.exp(-s * delay)
        spool_and_lag = -cmath.phase(response * cmath.exp(s * delay))
        assert phase_lag_rad(w, wv, zeta, tau, delay) == pytest.approx(spool_and_lag + w * delay, abs=1e-12)


def test_phase_lag_slope_at_low_frequency_is_the_lags_in_series() -> None:
    """d phi / d w at w -> 0 is 2 zeta / w_v + tau + T (the group delays), by central
    differences."""
    wv, zeta, tau, delay = 600.0, 0.7, 0.0007, 0.001
    h = 1e-3
    slope = (phase_lag_rad(h, wv, zeta, tau, delay) - phase_lag_rad(-h, wv, zeta, tau, delay)) / (2 * h)
    assert slope == pytest.approx(2 * zeta / wv + tau + delay, rel=1e-6)


def test_the_worst_phase_rises_with_frequency_and_the_bisection_finds_the_budget() -> None:
    sets = _sets()
    grid = np.linspace(1.0, 0.95 * sets.valve_natural_frequency_rad_per_s.min, 400)
    lags = [worst_phase(float(w), sets)[0] for w in grid]
    assert np.all(np.diff(lags) > 0)
    budget = 1.2
    w = frequency_for_phase(budget, sets)
    assert worst_phase(w, sets)[0] == pytest.approx(budget, abs=1e-5)
    # the worst corner is the slowest, best-damped spool with the longest lag
    assert worst_phase(w, sets)[1] == (565.0, 0.77, 0.001)


def test_designing_for_the_config_set_gives_the_current_gains_over_the_margin(cfg: ServiceConfig) -> None:
    verified = config_sets(cfg.realism, cfg.runtime.period_s)
    design = design_gains(verified, verified, cfg.model, cfg.arc)
    assert design.scale * GAIN_MARGIN == pytest.approx(1.0, rel=1e-5)
    assert design.k3s == cfg.arc.k3s
    assert design.k2s / design.k1_per_s == pytest.approx(cfg.arc.k2s / cfg.arc.k1_per_s)
    lead = design.loop_frequency_rad_per_s * design.prediction_horizon_s
    assert lead == pytest.approx(design.current_loop_frequency_rad_per_s * cfg.arc.prediction_horizon_s)
    theta1 = mass_scaled(cfg.model, cfg.arc.pressure_scale_pa)
    assert design.current_loop_frequency_rad_per_s == pytest.approx(
        loop_frequency_rad_per_s(60.0, 30.0, 100.0, theta1))


def test_a_known_lag_and_a_faster_valve_allow_more_gain(cfg: ServiceConfig) -> None:
    verified = config_sets(cfg.realism, cfg.runtime.period_s)

    def scale(sets: LoopSets) -> float:
        return design_gains(sets, verified, cfg.model, cfg.arc).scale
    assert scale(_sets(0.0)) > scale(_sets(0.001)) > 1.0
    slow = dataclasses.replace(_sets(), valve_natural_frequency_rad_per_s=Bounds(400.0, 360.0, 440.0))
    assert scale(slow) < scale(_sets())
    design = design_gains(_sets(), verified, cfg.model, cfg.arc)
    assert design.worst_phase_rad < design.phase_budget_rad
    assert set(design.partial_config()["arc"]) == {"k1_per_s", "k2s", "k3s", "prediction_horizon_s"}


def _datasheet_valve() -> Valve:
    """identify_valve on the datasheet spool (628 rad/s, 0.7) simulated exactly, 14-bit."""
    wv, zeta, period = 628.0, 0.7, 1e-3
    a = np.array([[0.0, 1.0, 0.0], [-wv ** 2, -2 * zeta * wv, wv ** 2], [0.0, 0.0, 0.0]])
    step = scipy.linalg.expm(a * period)
    u = np.repeat(np.random.default_rng(0).normal(0.0, 0.05, 2000), 5)
    state, y = np.zeros(2), np.zeros(u.size)
    for k in range(u.size):
        y[k] = state[0]
        state = step[:2, :2] @ state + step[:2, 2] * (u[k - 1] if k else 0.0)
    valve = identify_valve(period, [(u, np.round(y * 16384) / 16384)])
    assert not isinstance(valve, str), valve
    return valve


@pytest.fixture(scope="module")
def designed(cfg: ServiceConfig) -> tuple[GainDesign, ServiceConfig]:
    valve = _datasheet_valve()
    assert math.isclose(valve.natural_frequency_rad_per_s.value, 628.0, rel_tol=0.01)
    design = design_for_valve(valve, cfg.realism, cfg.model, cfg.arc, cfg.runtime.period_s)
    arc = dataclasses.replace(cfg.arc, **design.partial_config()["arc"])
    return design, dataclasses.replace(cfg, arc=arc)


def _run(cfg: ServiceConfig, plant: PlantOverrides, trajectory: TrajectoryConfig) -> tuple[float, float]:
    """(oscillation above 10 Hz, tracking RMS from 2 s) with FDI and the run-time
    oscillation reaction off, so that a limit cycle shows."""
    quiet = dataclasses.replace(cfg, fdi=dataclasses.replace(cfg.fdi, enabled=False),
                                oscillation=dataclasses.replace(cfg.oscillation, enabled=False))
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=20.0, plant=plant, trajectory=trajectory)
    run = run_closed_loop(sc, quiet)
    return oscillation_rms(run.command[2000:]), run.rms(2.0)


@pytest.mark.slow
@pytest.mark.parametrize(("spool", "damping", "lag", "mass"), [
    *[(w, z, lag, 30.0) for w in ("min", "max") for z in ("min", "max") for lag in ("min", "max")],
    ("min", "max", "max", 60.0)])
def test_the_designed_gains_do_not_limit_cycle_on_the_identified_corners(
        designed: tuple[GainDesign, ServiceConfig], cfg: ServiceConfig, spool: str, damping: str,
        lag: str, mass: float) -> None:
    """Every corner of the identified loop sets (spool, damping, sensor lag) at the light
    mass with stiff oil and k_q + 10 % on the fast sine, where the equal-phase gains
    limit-cycle (docs/controller_gains.md), and the slowest corner at the heavy mass."""
    design, service = designed
    valve = _datasheet_valve()
    w, z = valve.natural_frequency_rad_per_s.bounds(), valve.damping_ratio.bounds()
    lags = cfg.realism.pressure_sensor_lag_s
    plant = PlantOverrides(
        mass_kg=mass, bulk_modulus_pa=cfg.model.bulk_modulus_pa.max, flow_gain_factor=1.1,
        valve_natural_frequency_rad_per_s=w[0] if spool == "min" else w[1],
        valve_damping_ratio=z[0] if damping == "min" else z[1],
        pressure_sensor_lag_s=lags.min if lag == "min" else lags.max)
    oscillation, rms = _run(service, plant, FAST)
    assert design.scale > 1.2
    assert oscillation < OSCILLATION_RMS / 2
    assert rms < 1e-3


@pytest.mark.slow
def test_the_commissioned_datasheet_axis_tracks_better_than_with_the_shipped_gains(
        designed: tuple[GainDesign, ServiceConfig], cfg: ServiceConfig) -> None:
    _, service = designed
    _, shipped = _run(cfg, PlantOverrides(), cfg.trajectory)
    oscillation, rms = _run(service, PlantOverrides(), cfg.trajectory)
    _, pid = _run(dataclasses.replace(cfg, controller="pid"), PlantOverrides(), cfg.trajectory)
    assert oscillation < OSCILLATION_RMS / 2
    assert rms < 0.8 * shipped
    assert pid > 2.5 * rms


@pytest.mark.slow
def test_without_the_margin_the_slow_spool_corner_limit_cycles(cfg: ServiceConfig) -> None:
    """The margin is needed: the equal-phase gains (gain margin 1) limit-cycle at the
    identified set's slowest spool with the longest lag, light mass, fast sine."""
    valve = _datasheet_valve()
    design = design_for_valve(valve, cfg.realism, cfg.model, cfg.arc, cfg.runtime.period_s,
                              gain_margin=1.0)
    service = dataclasses.replace(cfg, arc=dataclasses.replace(cfg.arc, **design.partial_config()["arc"]))
    plant = PlantOverrides(
        mass_kg=30.0, bulk_modulus_pa=cfg.model.bulk_modulus_pa.max, flow_gain_factor=1.1,
        valve_natural_frequency_rad_per_s=valve.natural_frequency_rad_per_s.bounds()[0],
        valve_damping_ratio=valve.damping_ratio.bounds()[1],
        pressure_sensor_lag_s=cfg.realism.pressure_sensor_lag_s.max)
    oscillation, _ = _run(service, plant, FAST)
    assert oscillation > OSCILLATION_RMS
