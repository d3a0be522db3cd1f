"""Realism of the simulated axis (docs/plant_model.md, "Realism"): configuration and
overrides, and one physics check per effect that fails if the effect is modelled wrongly."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc.config_io import ConfigError, from_mapping
from dbc.messages import FaultKind
from sim_node import params
from sim_node.faults import PARAMETER_SLOT, FaultSpec, FaultState
from sim_node.params import PlantConfig, PlantOverrides, Realism, load_plant, to_array
from sim_node.plant import (
    effective_bulk_modulus,
    friction_level,
    integrate_period,
    integrate_period_lagged,
    rhs,
    rhs_vector,
    supply_pressure,
    underlap_flows,
)
from sim_node.simulator import Simulator

RATED_FLOW = 1.667e-4  # m^3/s, 10 L/min at 3.5 MPa per land (docs/reference_plant.md)
DROOP = 0.3e6 / RATED_FLOW  # 0.3 MPa at rated flow

#: every effect on at a moderate level (inside docs/reference_plant.md section 5)
ALL_ON = PlantOverrides(
    valve_natural_frequency_rad_per_s=500.0, valve_damping_ratio=0.6,
    coulomb_friction_n=55.0, static_friction_n=80.0, stribeck_velocity_m_per_s=0.005,
    external_leakage_1_m3_per_s_pa=5e-14, external_leakage_2_m3_per_s_pa=5e-14,
    supply_pressure_pa=6.8e6, supply_droop_pa_per_m3_per_s=DROOP,
    supply_ripple_pa=5e4, supply_ripple_hz=225.0,
    underlap_flow_gain_m3_per_s_sqrt_pa=1.8e-9, underlap_width=0.02,
    air_fraction=0.005,
    load_force_n=40.0, load_force_amplitude_n=30.0, load_force_period_s=4.0,
    pressure_sensor_lag_s=0.8e-3,
    position_noise_std_m=1.5e-6, pressure_noise_std_pa=7.5e3,
)


def _quiet(plant: PlantConfig, **realism: float) -> PlantConfig:
    """``plant`` without disturbance, with the given realism fields."""
    d = dataclasses.replace(plant.disturbance, sine_amplitude_n=0.0, noise_std_n=0.0)
    return dataclasses.replace(plant, disturbance=d,
                               realism=dataclasses.replace(plant.realism, **realism))


def _noiseless(plant: PlantConfig) -> PlantConfig:
    return plant.with_overrides(PlantOverrides(position_noise_std_m=0.0, pressure_noise_std_pa=0.0))


def _s(dp: float, dl: float = 1e4) -> float:
    """The regularised signed square root, written out again (docs eq. P6)."""
    return dp / (dp * dp + dl * dl) ** 0.25


# ---------------------------------------------------------------- configuration, overrides


def test_shipped_plant_has_every_effect_off(plant: PlantConfig) -> None:
    assert plant.realism == Realism()
    p = to_array(plant)
    assert p[params.I_FS] == p[params.I_FC]
    for slot in (params.I_KDROOP, params.I_RIPPLE, params.I_KU, params.I_AIR, params.I_TAU_P,
                 params.I_NULL):
        assert p[slot] == 0.0
    assert params.N_PARAMS == p.size == 36


def test_the_fault_slots_are_where_they_were() -> None:
    """faults.py writes these slots; the realism slots were appended after them."""
    assert (params.I_CTM, params.I_BETA, params.I_CEM1, params.I_CEM2) == (15, 12, 16, 17)
    assert (params.I_KQ1, params.I_KQ2) == (22, 23)
    new = [params.I_FS, params.I_VS, params.I_KDROOP, params.I_RIPPLE, params.I_RIPPLE_HZ,
           params.I_KU, params.I_XU, params.I_AIR, params.I_TAU_P, params.I_NULL]
    assert sorted(new) == list(range(26, params.N_PARAMS))


def test_each_override_lands_where_it_names(plant: PlantConfig) -> None:
    cfg = plant.with_overrides(ALL_ON)
    o = ALL_ON
    assert cfg.valve.natural_frequency_rad_per_s == o.valve_natural_frequency_rad_per_s
    assert cfg.valve.damping_ratio == o.valve_damping_ratio
    assert cfg.mechanics.coulomb_friction_n == o.coulomb_friction_n
    assert cfg.hydraulics.external_leakage_1_m3_per_s_pa == o.external_leakage_1_m3_per_s_pa
    assert cfg.hydraulics.external_leakage_2_m3_per_s_pa == o.external_leakage_2_m3_per_s_pa
    assert cfg.hydraulics.supply_pressure_pa == o.supply_pressure_pa
    assert cfg.sensors.position_noise_std_m == o.position_noise_std_m
    assert cfg.sensors.pressure_noise_std_pa == o.pressure_noise_std_pa
    for name in ("static_friction_n", "stribeck_velocity_m_per_s", "supply_droop_pa_per_m3_per_s",
                 "supply_ripple_pa", "supply_ripple_hz", "underlap_flow_gain_m3_per_s_sqrt_pa",
                 "underlap_width", "air_fraction", "load_force_n", "load_force_amplitude_n",
                 "load_force_period_s", "pressure_sensor_lag_s"):
        assert getattr(cfg.realism, name) == getattr(o, name), name
    p = to_array(cfg)
    assert (p[params.I_WV], p[params.I_ZV]) == (500.0, 0.6)
    assert (p[params.I_FC], p[params.I_FS], p[params.I_VS]) == (55.0, 80.0, 0.005)
    assert (p[params.I_PS], p[params.I_KDROOP]) == (6.8e6, DROOP)
    assert (p[params.I_RIPPLE], p[params.I_RIPPLE_HZ]) == (5e4, 225.0)
    assert (p[params.I_KU], p[params.I_XU], p[params.I_AIR]) == (1.8e-9, 0.02, 0.005)
    assert p[params.I_TAU_P] == 0.8e-3
    # the old overrides keep working, None keeps the file's value
    old = plant.with_overrides(PlantOverrides(mass_kg=55.0, flow_gain_factor=0.9))
    assert old.mechanics.mass_kg == 55.0
    assert old.valve.flow_gain_1_m3_per_s_sqrt_pa == pytest.approx(0.9 * 8.91e-8)
    assert old.realism == plant.realism and old.sensors == plant.sensors
    assert plant.with_overrides(PlantOverrides()) == plant
    # F_s follows an overridden F_c while Stribeck friction is off
    fc = plant.with_overrides(PlantOverrides(coulomb_friction_n=70.0))
    assert to_array(fc)[params.I_FS] == 70.0


def test_overrides_parse_from_a_scenario_mapping_and_are_checked(plant: PlantConfig) -> None:
    got = from_mapping(PlantOverrides, {"air_fraction": 0.005, "supply_ripple_hz": 225,
                                        "static_friction_n": 80.0}, source="s.yaml", path="plant")
    assert got == PlantOverrides(air_fraction=0.005, supply_ripple_hz=225.0, static_friction_n=80.0)
    with pytest.raises(ConfigError, match=r"plant\.air_fraction: must be <= 0.1"):
        from_mapping(PlantOverrides, {"air_fraction": 0.5}, source="s.yaml", path="plant")
    with pytest.raises(ValueError, match="pressure_sensor_lag_s"):
        PlantOverrides(pressure_sensor_lag_s=-1e-3)
    with pytest.raises(ValueError, match="static_friction_n"):
        plant.with_overrides(PlantOverrides(static_friction_n=40.0))  # below F_c = 52 N
    with pytest.raises(ValueError, match="relief_pressure_pa"):
        plant.with_overrides(PlantOverrides(supply_pressure_pa=9e6))  # above the relief valves


def test_realism_section_in_yaml(tmp_path: Path) -> None:
    base = (Path(__file__).resolve().parents[2] / "config" / "plant.yaml").read_text()
    head = base.split("\nrealism:")[0]
    (tmp_path / "none.yaml").write_text(head + "\n")
    assert load_plant(tmp_path / "none.yaml").realism == Realism()  # the section is optional
    (tmp_path / "on.yaml").write_text(head + "\nrealism:\n  air_fraction: 0.005\n"
                                      "  static_friction_n: 80.0\n  supply_ripple_hz: 225\n")
    r = load_plant(tmp_path / "on.yaml").realism
    assert (r.air_fraction, r.static_friction_n, r.supply_ripple_hz) == (0.005, 80.0, 225.0)
    for text, words in (("  air_fraction: -0.1\n", r"realism\.air_fraction: must be >= 0"),
                        ("  bogus_s: 1\n", r"realism\.bogus_s: unknown key"),
                        ("  static_friction_n: 10.0\n", "must be at least")):
        (tmp_path / "bad.yaml").write_text(head + "\nrealism:\n" + text)
        with pytest.raises(ConfigError, match=words):
            load_plant(tmp_path / "bad.yaml")


# ---------------------------------------------------------------- R1 spool bandwidth, damping


def test_spool_step_response_has_the_overridden_frequency_and_damping(plant: PlantConfig) -> None:
    wv, zv = 450.0, 0.55
    p = to_array(plant.with_overrides(PlantOverrides(valve_natural_frequency_rad_per_s=wv,
                                                     valve_damping_ratio=zv)))
    y = np.array([0.0, 0.0, 2.0e6, 3.39e6, 0.0, 0.0])
    wd = wv * math.sqrt(1 - zv * zv)
    for k in range(1, 16):
        integrate_period(y, 1.0, 0.0, p, 1e-3, 10)
        t = k * 1e-3
        decay = math.exp(-zv * wv * t)
        want = 1 - decay * (math.cos(wd * t) + zv / math.sqrt(1 - zv * zv) * math.sin(wd * t))
        assert y[4] == pytest.approx(want, abs=1e-6)


# ---------------------------------------------------------------- R2 pressure-sensor lag


def test_sensor_lag_step_response_has_the_configured_time_constant(plant: PlantConfig) -> None:
    """True pressures constant (closed valve, balanced piston, no leakage), the transducers
    start off by a step: their error decays as exp(-t / tau), exactly."""
    tau = 0.7e-3
    h = dataclasses.replace(plant.hydraulics, internal_leakage_m3_per_s_pa=0.0)
    cfg = dataclasses.replace(plant, hydraulics=h,
                              realism=dataclasses.replace(plant.realism, pressure_sensor_lag_s=tau))
    p = to_array(cfg)
    p2 = 3.0e6
    y = np.array([0.0, 0.0, p2 * p[params.I_A2] / p[params.I_A1], p2, 0.0, 0.0])
    truth = np.array([y[2], y[3], p[params.I_PS]])
    step = np.array([1e5, -2e5, 5e4])
    z = truth + step
    for k in range(1, 6):
        integrate_period_lagged(y, z, 0.0, 0.0, p, 1e-3, 10, (k - 1) * 1e-3)
        np.testing.assert_allclose(z - truth, step * math.exp(-k * 1e-3 / tau), rtol=1e-9, atol=1e-6)


def test_readings_lag_the_true_pressure(plant: PlantConfig) -> None:
    """With tau = 1 ms (one period) the reading at t_k is close to the truth at t_k-1, far
    from the truth at t_k during a transient."""
    cfg = _noiseless(_quiet(plant, pressure_sensor_lag_s=1e-3))
    sim = Simulator(cfg, 1)
    truth, reading, sensed = [], [], []
    for k in range(400):
        truth.append(sim.state.p1_pa)
        reading.append(sim.measure().p1_pa)
        sensed.append(sim.sensed_pressures_pa[0])
        sim.step(0.4 if k >= 50 else 0.0)
    truth_a, reading_a, sensed_a = np.array(truth), np.array(reading), np.array(sensed)
    assert np.max(np.abs(reading_a - sensed_a)) <= 500.0  # quantisation of the lagged value
    now = np.max(np.abs(sensed_a[1:] - truth_a[1:]))
    delayed = np.max(np.abs(sensed_a[1:] - truth_a[:-1]))
    assert now > 2e4  # the lag is visible
    assert delayed < 0.2 * now  # and is about one time constant of delay


# ---------------------------------------------------------------- R3 supply set point, droop, ripple


def _droop_params(plant: PlantConfig, kd: float = DROOP, ku: float = 0.0) -> np.ndarray:
    return to_array(_quiet(plant, supply_droop_pa_per_m3_per_s=kd,
                           underlap_flow_gain_m3_per_s_sqrt_pa=ku))


def test_droop_lowers_the_supply_by_k_times_the_flow_drawn(plant: PlantConfig) -> None:
    p = _droop_params(plant)
    kq, ps0 = p[params.I_KQ1], p[params.I_PS]
    # rated conditions: spool fully open, 3.5 MPa across the inlet land before the droop
    ps = supply_pressure(1.0, 3.5e6, 3.5e6, p, 0.0)
    q = kq * _s(ps - 3.5e6)
    assert ps == pytest.approx(ps0 - DROOP * q, abs=1e-6)
    assert 0.27e6 < ps0 - ps < 0.3e6  # 0.3 MPa at the rated flow, a little less at the drooped drop
    # x_v < 0 draws from the supply into chamber 2
    ps = supply_pressure(-0.4, 2e6, 4e6, p, 0.0)
    assert ps == pytest.approx(ps0 - DROOP * 0.4 * p[params.I_KQ2] * _s(ps - 4e6), abs=1e-6)
    # at null with a critically lapped valve nothing is drawn
    assert supply_pressure(0.0, 2e6, 4e6, p, 0.0) == ps0
    # the underlap draws k_u (s(P_s - P1) + s(P_s - P2)) at null
    pu = _droop_params(plant, ku=5e-9)
    ps = supply_pressure(0.0, 2e6, 4e6, pu, 0.0)
    assert ps == pytest.approx(ps0 - DROOP * 5e-9 * (_s(ps - 2e6) + _s(ps - 4e6)), abs=1e-6)


@pytest.mark.parametrize("kd", [DROOP, 1e10])
def test_droop_solution_is_exact_and_smooth_over_the_state_space(plant: PlantConfig, kd: float) -> None:
    """Newton's fixed iterations solve P_s = P_s0 - k Q_s(P_s) to < 1e-3 Pa everywhere, up to
    the largest droop and underlap allowed, and dP_s/dP1 equals the implicit derivative."""
    p = _droop_params(plant, kd=kd, ku=1e-8)
    ps0 = p[params.I_PS]
    rng = np.random.default_rng(5)
    for _ in range(300):
        xv, p1, p2 = rng.uniform(-1, 1), rng.uniform(-1e3, 8.2e6), rng.uniform(-1e3, 8.2e6)
        ps = supply_pressure(xv, p1, p2, p, 0.0)
        lam = max(1 - abs(xv) / 0.02, 0.0)
        q = (p[params.I_KQ1] * xv * _s(ps - p1) if xv >= 0 else -p[params.I_KQ2] * xv * _s(ps - p2))
        q += 1e-8 * lam * (_s(ps - p1) + _s(ps - p2))
        assert abs(ps - (ps0 - kd * q)) < 1e-3
    # implicit derivative: dP_s/dP1 = k kq x s'(d) / (1 + k kq x s'(d)), d = P_s - P1
    xv, p1, p2 = 0.6, 3.0e6, 4.0e6
    ps = supply_pressure(xv, p1, p2, p, 0.0)
    d, dl = ps - p1, 1e4
    ds = (0.5 * d * d + dl * dl) / (d * d + dl * dl) ** 1.25
    g = kd * p[params.I_KQ1] * xv * ds
    fd = (supply_pressure(xv, p1 + 10.0, p2, p, 0.0) - supply_pressure(xv, p1 - 10.0, p2, p, 0.0)) / 20.0
    assert fd == pytest.approx(g / (1 + g), rel=1e-5)


def test_the_chambers_see_the_drooped_supply(plant: PlantConfig) -> None:
    """rhs with droop equals rhs without droop at the solved supply pressure, bit for bit."""
    p = _droop_params(plant)
    off = p.copy()
    for xv in (0.7, -0.3):
        y = (0.01, 0.05, 2.5e6, 3.8e6, xv, 3.0)
        ps = supply_pressure(xv, y[2], y[3], p, 0.0)
        off[params.I_KDROOP], off[params.I_PS] = 0.0, ps
        assert rhs(*y, 0.5, 3.0, p) == rhs(*y, 0.5, 3.0, off)
        off[params.I_PS] = p[params.I_PS]
        assert rhs(*y, 0.5, 3.0, p) != rhs(*y, 0.5, 3.0, off)


def test_supply_set_point_override(plant: PlantConfig) -> None:
    sim = Simulator(plant.with_overrides(PlantOverrides(supply_pressure_pa=7.35e6)), 1)
    assert sim.supply_pressure_pa == 7.35e6
    assert sim.params[params.I_PS] == 7.35e6


def _p1_truth(cfg: PlantConfig, u: float, periods: int) -> np.ndarray:
    return _truth(cfg, u, periods)[:, 0]


def _truth(cfg: PlantConfig, u: float, periods: int) -> np.ndarray:
    """[P1, x_L] of a run with the command u held."""
    sim = Simulator(cfg, 1)
    out = np.empty((periods, 2))
    for k in range(periods):
        out[k] = sim.state.p1_pa, sim.state.position_m
        sim.step(u)
    return out


def test_ripple_appears_at_its_frequency_in_the_chamber_pressures(plant: PlantConfig) -> None:
    base = _quiet(plant)
    rippled = _quiet(plant, supply_ripple_pa=5e4, supply_ripple_hz=125.0)
    sim = Simulator(rippled, 1)
    for k in range(50):  # the supply itself: P_s0 + A sin(2 pi f t) at the samples
        assert sim.supply_pressure_pa == pytest.approx(7e6 + 5e4 * math.sin(2 * math.pi * 125.0 * k * 1e-3),
                                                       abs=1e-6)
        sim.step(0.0)
    ref = _truth(base, 0.1, 1000)
    diff = _p1_truth(rippled, 0.1, 1000) - ref[:, 0]
    spec = np.abs(np.fft.rfft(diff - diff.mean()))
    freqs = np.fft.rfftfreq(diff.size, 1e-3)
    assert freqs[np.argmax(spec)] == 125.0
    amplitude = 2 * spec.max() / diff.size
    # far above the hydraulic mode the piston hardly moves at 125 Hz: chamber 1 is its
    # compliance V1 / beta fed through the open land, dQ = k_q x_v dP_s / (2 sqrt(P_s - P1)),
    # so dP1 = beta k_q x_v A / (2 V1 sqrt(P_s - P1) omega) (182 Pa here; measured 187)
    p1, v1 = ref[100:, 0].mean(), 1.2e-4 + 4.91e-4 * ref[100:, 1].mean()
    want = 2e8 * 8.91e-8 * 0.1 * 5e4 / (2 * v1 * math.sqrt(7e6 - p1) * 2 * math.pi * 125.0)
    assert amplitude == pytest.approx(want, rel=0.15)


def test_ripple_is_continuous_in_time_not_held_per_period(plant: PlantConfig) -> None:
    """A 1 kHz ripple is zero at every 1 ms sample: held per period it would do nothing."""
    rippled = _quiet(plant, supply_ripple_pa=5e4, supply_ripple_hz=1000.0)
    sim = Simulator(rippled, 1)
    assert abs(sim.supply_pressure_pa - 7e6) < 1e-6
    diff = _p1_truth(rippled, 0.3, 100) - _p1_truth(_quiet(plant), 0.3, 100)
    assert np.max(np.abs(diff)) > 20.0  # measured about 80 Pa


# ---------------------------------------------------------------- R4 Stribeck friction


def test_stribeck_level_is_static_at_rest_and_coulomb_when_sliding(plant: PlantConfig) -> None:
    cfg = plant.with_overrides(PlantOverrides(static_friction_n=80.0, stribeck_velocity_m_per_s=0.005))
    p = to_array(cfg)
    assert friction_level(0.0, p) == 80.0
    assert friction_level(1e-7, p) == pytest.approx(80.0, rel=1e-9)
    assert friction_level(0.005, p) == pytest.approx(52.0 + 28.0 / math.e)
    assert friction_level(0.05, p) == pytest.approx(52.0, rel=1e-12)
    assert friction_level(-0.005, p) == friction_level(0.005, p)
    # rhs: the extra force over the Coulomb law is (F_s - F_c) exp(-(v/v_s)^2) tanh(v/v_c)
    off = to_array(plant)
    for v in (-0.02, -0.004, 1e-4, 0.003, 0.01):
        y = (0.0, v, 2.0e6, 3.39e6, 0.0, 0.0)
        dm = (rhs(*y, 0.0, 0.0, off)[1] - rhs(*y, 0.0, 0.0, p)[1]) * p[params.I_MASS]
        want = 28.0 * math.exp(-(v / 0.005) ** 2) * math.tanh(v / 0.005)
        assert dm == pytest.approx(want, rel=1e-6, abs=1e-9)


# ---------------------------------------------------------------- R5 null underlap


def test_underlap_leaks_only_near_null(plant: PlantConfig) -> None:
    ku, width = 2e-9, 0.02
    cfg = _quiet(plant, underlap_flow_gain_m3_per_s_sqrt_pa=ku, underlap_width=width)
    p, off = to_array(cfg), to_array(plant)
    ps, p1, p2 = 7e6, 2.0e6, 4.5e6
    qa, qb = underlap_flows(0.0, p1, p2, ps, p)
    assert qa == pytest.approx(ku * (_s(ps - p1) - _s(p1)), rel=1e-12)
    assert qb == pytest.approx(ku * (_s(ps - p2) - _s(p2)), rel=1e-12)
    assert qa > 0 > qb  # chamber 1 below half supply fills, chamber 2 above it empties
    half = underlap_flows(0.5 * width, p1, p2, ps, p)
    assert half == pytest.approx((0.5 * qa, 0.5 * qb), rel=1e-12)  # closes linearly
    assert underlap_flows(-0.5 * width, p1, p2, ps, p) == half
    # the pressure at which a chamber's underlap flow vanishes is half the supply
    assert underlap_flows(0.0, 3.5e6, 3.5e6, ps, p) == (0.0, 0.0)
    y = (0.0, 0.0, p1, p2, 0.0, 0.0)
    got, ref = rhs(*y, 0.0, 0.0, p), rhs(*y, 0.0, 0.0, off)
    assert got[2] - ref[2] == pytest.approx(p[params.I_BETA] / p[params.I_VH1] * qa, rel=1e-9)
    assert got[3] - ref[3] == pytest.approx(p[params.I_BETA] / p[params.I_VH2] * qb, rel=1e-9)
    for xv in (width, -width, 0.05, -0.5, 1.0):  # outside the underlap: the reference model
        y = (0.01, 0.1, p1, p2, xv, 0.0)
        assert rhs(*y, 0.3, 0.0, p) == rhs(*y, 0.3, 0.0, off)


# ---------------------------------------------------------------- R6 entrained air


def _beta_eff_from_volumes(pg: float, beta: float, a: float) -> float:
    """Volume a of air (isothermal: V P_abs constant) and 1 - a of oil at atmospheric
    pressure; the mixture's modulus is volume over total compliance."""
    pabs = pg + 101325.0
    v_air = a * 101325.0 / pabs
    v_oil = 1.0 - a
    return (v_air + v_oil) / (v_oil / beta + v_air / pabs)


def test_effective_bulk_modulus_falls_with_pressure(plant: PlantConfig) -> None:
    beta, a = 2e8, 0.005
    assert effective_bulk_modulus(3e6, beta, 0.0) == beta  # no air: exactly beta
    # the numbers of docs/reference_plant.md section 5
    for pg, want in ((0.2e6, 0.94e8), (0.5e6, 1.56e8), (1.16e6, 1.88e8), (2.36e6, 1.97e8)):
        assert effective_bulk_modulus(pg, beta, a) == pytest.approx(want, abs=0.005e8)  # as rounded there
    for pg in np.linspace(0.0, 8e6, 17):
        assert effective_bulk_modulus(pg, beta, a) == pytest.approx(_beta_eff_from_volumes(pg, beta, a),
                                                                   rel=1e-12)
    values = [effective_bulk_modulus(pg, beta, a) for pg in np.linspace(0.0, 8e6, 81)]
    assert np.all(np.diff(values) > 0) and values[-1] < beta
    assert beta - effective_bulk_modulus(8e6, beta, a) < 0.002 * beta  # tends to beta
    # the continuity equations use it per chamber
    p = to_array(_quiet(plant, air_fraction=a))
    off = to_array(plant)
    y = (0.01, 0.05, 0.4e6, 5.0e6, 0.2, 0.0)
    got, ref = rhs(*y, 0.2, 0.0, p), rhs(*y, 0.2, 0.0, off)
    assert got[2] / ref[2] == pytest.approx(effective_bulk_modulus(0.4e6, beta, a) / beta, rel=1e-12)
    assert got[3] / ref[3] == pytest.approx(effective_bulk_modulus(5.0e6, beta, a) / beta, rel=1e-12)
    assert got[:2] == ref[:2] and got[4:] == ref[4:]


# ---------------------------------------------------------------- R7 external load force


def test_load_force_is_carried_by_the_chamber_pressures(plant: PlantConfig) -> None:
    """Closed valve, no leakage: the piston settles where A1 P1 - A2 P2 balances the load."""
    tight = plant.with_overrides(PlantOverrides(internal_leakage_m3_per_s_pa=0.0))

    def settle(load: float) -> float:
        sim = Simulator(_noiseless(_quiet(tight, load_force_n=load)), 1)
        for _ in range(1500):
            sim.step(0.0)
        s = sim.state
        return s.p1_pa * 4.91e-4 - s.p2_pa * 2.90e-4

    assert settle(100.0) - settle(0.0) == pytest.approx(-100.0, abs=0.05)
    sine = Simulator(_quiet(plant, load_force_n=20.0, load_force_amplitude_n=30.0,
                            load_force_period_s=0.4), 1)
    values = []
    for _ in range(401):
        values.append(sine.load_force_n())
        sine.step(0.0)
    assert values[0] == 20.0 and values[100] == pytest.approx(50.0) and values[300] == pytest.approx(-10.0)


# ---------------------------------------------------------------- R8 sensor noise, R9 supply reading


def _noise(cfg: PlantConfig, periods: int = 4000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    sim = Simulator(cfg, 9)
    err, supply, supply_truth = np.empty((periods, 3)), np.empty(periods), np.empty(periods)
    for k in range(periods):
        r, s = sim.measure(), sim.state
        err[k] = (r.position_m - s.position_m, r.p1_pa - s.p1_pa, r.p2_pa - s.p2_pa)
        supply[k] = sim.supply_reading_pa()
        assert sim.supply_reading_pa() == supply[k]  # the same within a period
        supply_truth[k] = sim.supply_pressure_pa
        sim.step(0.2 * math.sin(2 * math.pi * 1.0 * k * 1e-3))
    return err, supply, supply_truth


def test_noise_overrides_scale_the_measured_noise(plant: PlantConfig) -> None:
    nominal, _, _ = _noise(plant)
    for factor in (0.5, 2.0):
        cfg = plant.with_overrides(PlantOverrides(position_noise_std_m=factor * 1e-6,
                                                  pressure_noise_std_pa=factor * 5e3))
        err, _, _ = _noise(cfg)
        pos = math.sqrt((factor * 1e-6) ** 2 + 1e-12 / 12)  # quantisation adds resolution^2 / 12
        prs = math.sqrt((factor * 5e3) ** 2 + 1e6 / 12)
        assert np.std(err[:, 0]) == pytest.approx(pos, rel=0.05)
        assert np.std(err[:, 1:], axis=0) == pytest.approx([prs, prs], rel=0.05)
        # the same draws, scaled: the streams are untouched by the override
        assert np.max(np.abs(err[:, 1:] - factor * nominal[:, 1:])) <= 1e3 * (1 + factor) / 2 + 1e-6


def test_supply_reading_has_the_right_mean_and_std(plant: PlantConfig) -> None:
    err, supply, truth = _noise(plant)
    assert np.all(truth == 7e6)
    counts = supply / 1e3
    assert np.array_equal(counts, np.round(counts))
    assert abs(np.mean(supply) - 7e6) < 4 * 5e3 / math.sqrt(supply.size)
    assert np.std(supply) == pytest.approx(math.sqrt(5e3**2 + 1e6 / 12), rel=0.05)
    assert abs(np.corrcoef(supply - 7e6, err[:, 1])[0, 1]) < 0.05  # its own random stream
    # with droop and ripple it reports the true supply pressure plus noise
    cfg = _quiet(plant, supply_droop_pa_per_m3_per_s=DROOP, supply_ripple_pa=5e4, supply_ripple_hz=60.0)
    _, supply, truth = _noise(cfg)
    assert np.ptp(truth) > 9e4
    assert abs(np.mean(supply - truth)) < 4 * 5e3 / math.sqrt(supply.size)
    assert np.std(supply - truth) == pytest.approx(math.sqrt(5e3**2 + 1e6 / 12), rel=0.05)


# ---------------------------------------------------------------- all effects together


def _all_on_params(plant: PlantConfig) -> np.ndarray:
    return to_array(plant.with_overrides(ALL_ON))


def test_integrator_derivative_matches_rhs_with_every_effect_on(plant: PlantConfig) -> None:
    """(y(t0+h) - y(t0-h)) / 2h from the integrator equals rhs(y, t0) to O(h^2), ripple time
    included; states in the underlap (0 < x_v < width) and outside it."""
    p = _all_on_params(plant)
    for y0 in (np.array([0.01, 0.004, 2.5e6, 3.2e6, 0.01, 1.0]),
               np.array([-0.02, -0.05, 0.6e6, 4.2e6, -0.3, -5.0])):
        t0 = 0.0123
        want = rhs_vector(y0, 0.2, 5.0, p, t0)
        errs = []
        for h in (1e-6, 5e-7):
            fwd, bwd = y0.copy(), y0.copy()
            integrate_period(fwd, 0.2, 5.0, p, h, 1, t0)
            integrate_period(bwd, 0.2, 5.0, p, -h, 1, t0)
            errs.append(np.abs((fwd - bwd) / (2 * h) - want) / (np.abs(want) + 1e-9))
        assert np.all(errs[0] < 1e-4)
        big = errs[0] > 1e-9
        assert np.all(errs[1][big] < errs[0][big] / 2.5)


def test_rk4_order_is_four_with_every_effect_on(plant: PlantConfig) -> None:
    p = _all_on_params(plant)
    for y0, u in ((np.array([0.0, 0.02, 2.2e6, 3.3e6, 0.3, 0.0]), 0.4),
                  (np.array([0.0, 0.002, 2.2e6, 3.3e6, 0.01, 0.0]), 0.01)):
        def run(substeps: int, y0: np.ndarray = y0, u: float = u) -> np.ndarray:
            y = y0.copy()
            for k in range(10):
                integrate_period(y, u, 3.0, p, 1e-3, substeps, k * 1e-3)
            return y

        ref = run(640)
        e = [float(np.max(np.abs(run(n) - ref) / np.abs(ref).clip(1e-3))) for n in (5, 10, 20)]
        orders = [math.log2(e[0] / e[1]), math.log2(e[1] / e[2])]
        assert all(3.5 < o < 4.5 for o in orders), orders
        assert e[1] < 1e-6


@settings(max_examples=100, deadline=None)
@given(
    x=st.floats(-0.11, 0.11), v=st.floats(-0.3, 0.3), p1=st.floats(-1e3, 8.5e6),
    p2=st.floats(-1e3, 8.5e6), xv=st.floats(-1, 1), w=st.floats(-50, 50), u=st.floats(-1, 1),
    t=st.floats(0.0, 100.0),
)
def test_rhs_numba_and_python_agree_with_every_effect_on(plant, x, v, p1, p2, xv, w, u, t) -> None:
    p = _all_on_params(plant)
    args = (x, v, p1, p2, xv, w, u, 7.0, p, t)
    got = rhs(*args)
    assert all(math.isfinite(g) for g in got)
    np.testing.assert_allclose(got, rhs.py_func(*args), rtol=1e-12, atol=1e-300)


def test_faults_change_only_their_slots_with_every_effect_on(plant: PlantConfig) -> None:
    healthy = _all_on_params(plant)
    specs = {FaultKind.INTERNAL_LEAKAGE: 5e-12, FaultKind.BULK_MODULUS: 0.6e8,
             FaultKind.EXTERNAL_LEAKAGE_1: 3e-12, FaultKind.EXTERNAL_LEAKAGE_2: 3e-12,
             FaultKind.VALVE_GAIN: 0.6}
    for kind, magnitude in specs.items():
        state = FaultState(healthy)
        state.inject(FaultSpec(kind, magnitude), 0.0)
        out = np.empty_like(healthy)
        assert state.plant_params(1.0, out)
        changed = np.nonzero(out != healthy)[0].tolist()
        want = [params.I_KQ1, params.I_KQ2] if kind is FaultKind.VALVE_GAIN else [PARAMETER_SLOT[kind]]
        assert changed == want, kind
    # and a sensor bias adds to the lagged reading
    sim = Simulator(_noiseless(plant.with_overrides(ALL_ON)), 1)
    ref = Simulator(_noiseless(plant.with_overrides(ALL_ON)), 1)
    sim.inject(FaultSpec(FaultKind.P1_BIAS, 2e5))
    for _ in range(20):
        assert sim.measure().p1_pa - ref.measure().p1_pa == 2e5
        sim.step(0.1)
        ref.step(0.1)


@pytest.mark.slow
def test_healthy_closed_loop_with_every_effect_on_stays_bounded(plant: PlantConfig, cfg) -> None:
    """The service's ARC (fault detection off: its config still states the reference plant,
    and its FDI reacts to the supply set point and droop, which is not the simulator's to
    judge) on an axis with every effect at a moderate level: finite, tracking, pressures
    physical, command unsaturated."""
    from ehfdi.harness import run_closed_loop
    from ehfdi.scenario import load_scenario

    service = dataclasses.replace(cfg, fdi=dataclasses.replace(cfg.fdi, enabled=False),
                                  accommodation=dataclasses.replace(cfg.accommodation, enabled=False))
    scenario = dataclasses.replace(load_scenario("healthy"), duration_s=6.0)
    run = run_closed_loop(scenario, service, plant=plant.with_overrides(ALL_ON))
    for series in (run.position_m, run.p1_pa, run.p2_pa, run.command):
        assert np.all(np.isfinite(series))
    # measured 2-20 s: RMS 0.028 mm, max |e| 0.106 mm (reference plant 0.025 / 0.105 mm)
    assert run.rms(2.0) < 0.1e-3
    assert run.max_abs(2.0) < 0.5e-3
    assert np.all(np.abs(run.command) < 0.8)
    for pressure in (run.p1_pa, run.p2_pa):
        assert pressure.min() > 0.5e6 and pressure.max() < 7e6
