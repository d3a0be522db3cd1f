"""Simulator: sensors, faults (each changes exactly what it names), determinism."""

import numpy as np
import pytest

from dbc.messages import FaultKind
from sim_node import params
from sim_node.faults import FaultSpec, ScheduledFault, load_catalogue
from sim_node.params import PlantConfig
from sim_node.simulator import Simulator, quantise


def _drive(sim: Simulator, periods: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    readings, states, packed = [], [], []
    for k in range(periods):
        r = sim.measure()
        readings.append((r.position_m, r.p1_pa, r.p2_pa))
        s = sim.state
        states.append((s.position_m, s.velocity_m_per_s, s.p1_pa, s.p2_pa))
        packed.append(np.array(sim.params))
        u = 0.3 * np.sin(2 * np.pi * 1.5 * k * 1e-3) - 30.0 * r.position_m
        sim.step(u)
    return np.array(readings), np.array(states), np.array(packed)


def test_seeded_runs_are_bit_identical(plant: PlantConfig) -> None:
    a = _drive(Simulator(plant, 7), 3000)
    b = _drive(Simulator(plant, 7), 3000)
    c = _drive(Simulator(plant, 8), 3000)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], c[0])


def test_sensor_resolution_noise_and_range(plant: PlantConfig) -> None:
    sim = Simulator(plant, 3)
    r, s, _ = _drive(sim, 4000)
    pos_counts = r[:, 0] / 1e-6
    assert np.allclose(pos_counts, np.round(pos_counts), atol=1e-6)
    p_counts = r[:, 1:] / 1e3
    assert np.allclose(p_counts, np.round(p_counts), atol=1e-9)
    # noise statistics (quantisation adds resolution^2/12)
    assert np.std(r[:, 0] - s[:, 0]) == pytest.approx(np.sqrt(1e-12 + 1e-12 / 12), rel=0.1)
    assert np.std(r[:, 1] - s[:, 2]) == pytest.approx(5e3, rel=0.1)
    assert quantise(12e6, 1e3, 0.0, 10e6) == 10e6
    assert quantise(-3.0, 1e3, 0.0, 10e6) == 0.0


def test_measure_is_idempotent_within_a_period(plant: PlantConfig) -> None:
    sim = Simulator(plant, 1)
    assert sim.measure() is sim.measure()


SLOTS = {
    FaultKind.INTERNAL_LEAKAGE: [params.I_CTM],
    FaultKind.BULK_MODULUS: [params.I_BETA],
    FaultKind.EXTERNAL_LEAKAGE_1: [params.I_CEM1],
    FaultKind.EXTERNAL_LEAKAGE_2: [params.I_CEM2],
    FaultKind.VALVE_GAIN: [params.I_KQ1, params.I_KQ2],
    FaultKind.VALVE_NULL_SHIFT: [params.I_NULL],
}


@pytest.mark.slow
@pytest.mark.parametrize("fault_id", list(load_catalogue()))
def test_each_catalogue_fault_changes_exactly_what_it_names(plant: PlantConfig, fault_id: str) -> None:
    entry = load_catalogue()[fault_id]
    onset_k = 500
    sched = (ScheduledFault(entry.spec(), onset_k * 1e-3),)
    periods = onset_k + int(entry.ramp_s * 1000) + 1000
    healthy = _drive(Simulator(plant, 5), periods)
    faulty = _drive(Simulator(plant, 5, sched), periods)
    (rh, sh, ph), (rf, sf, pf) = healthy, faulty
    # identical up to the onset
    assert np.array_equal(rh[:onset_k], rf[:onset_k])
    assert np.array_equal(sh[:onset_k + 1], sf[:onset_k + 1])
    kind = entry.kind
    if kind in SLOTS:
        changed = np.nonzero(np.any(ph != pf, axis=0))[0].tolist()
        assert changed == SLOTS[kind]
        after = pf[onset_k + (int(entry.ramp_s * 1000) if entry.ramp_s else 0), SLOTS[kind][0]]
        if kind is FaultKind.VALVE_GAIN:
            assert after == pytest.approx(ph[0, params.I_KQ1] * entry.magnitude)
        else:
            assert after == pytest.approx(entry.magnitude)
        assert not np.array_equal(sh, sf)  # the plant responds
        return
    # sensor faults: the plant's truth is untouched, only one reading changes
    assert np.array_equal(ph, pf)
    col = {FaultKind.P1_BIAS: 1, FaultKind.P2_BIAS: 2, FaultKind.POSITION_DRIFT: 0,
           FaultKind.P1_STUCK: 1}[kind]
    others = [c for c in range(3) if c != col]
    # the closed loop of _drive feeds the position back, so compare truth only where open
    if col != 0:
        assert np.array_equal(sh, sf)
        assert np.array_equal(rh[:, others], rf[:, others])
    diff = rf[onset_k:, col] - rh[onset_k:, col]
    t = np.arange(diff.size) * 1e-3
    if kind is FaultKind.POSITION_DRIFT:
        expected = entry.magnitude * t
        # position feedback through _drive moves the truth: compare reading minus truth
        bias = (rf[onset_k:, 0] - sf[onset_k:, 0]) - (rh[onset_k:, 0] - sh[onset_k:, 0])
        assert np.allclose(bias, expected, atol=2.5e-6)
    elif kind is FaultKind.P1_STUCK:
        assert np.all(rf[onset_k:, 1] == rf[onset_k, 1])
        assert rf[onset_k, 1] == rh[onset_k, 1]
    else:
        assert np.allclose(diff, entry.magnitude, atol=1.5e3)


def test_ramp_fault_and_clear(plant: PlantConfig) -> None:
    sim = Simulator(plant, 1)
    for _ in range(100):
        sim.step(0.0)
    sim.inject(FaultSpec(FaultKind.INTERNAL_LEAKAGE, 5e-12, 1.0))
    healthy = plant.hydraulics.internal_leakage_m3_per_s_pa
    values = []
    for _ in range(1200):
        sim.step(0.0)
        values.append(sim.params[params.I_CTM])
    assert values[499] == pytest.approx(healthy + (5e-12 - healthy) * 0.5, rel=1e-2)
    assert values[-1] == pytest.approx(5e-12)
    assert np.all(np.diff(values) >= 0)
    assert sim.clear(FaultKind.INTERNAL_LEAKAGE)
    assert sim.params[params.I_CTM] == healthy
    assert not sim.clear(FaultKind.INTERNAL_LEAKAGE)


def test_scheduled_clear(plant: PlantConfig) -> None:
    spec = FaultSpec(FaultKind.P2_BIAS, -2e5, 0.0)
    sim = Simulator(plant, 1, (ScheduledFault(spec, 0.1, 0.2),))
    ref = Simulator(plant, 1)
    diffs = []
    for _ in range(300):
        diffs.append(sim.measure().p2_pa - ref.measure().p2_pa)
        sim.step(0.0)
        ref.step(0.0)
    assert diffs[50] == 0 and diffs[150] == -2e5 and diffs[250] == 0


def test_nan_command_is_treated_as_centre(plant: PlantConfig) -> None:
    a, b = Simulator(plant, 1), Simulator(plant, 1)
    for _ in range(50):
        a.step(float("nan"))
        b.step(0.0)
    assert a.state == b.state


def test_invalid_fault_magnitudes_are_refused() -> None:
    with pytest.raises(ValueError):
        FaultSpec(FaultKind.INTERNAL_LEAKAGE, -1e-12)
    with pytest.raises(ValueError):
        FaultSpec(FaultKind.BULK_MODULUS, 0.0)
    with pytest.raises(ValueError):
        FaultSpec(FaultKind.P1_STUCK, 1.0)
    with pytest.raises(ValueError):
        FaultSpec(FaultKind.P1_BIAS, None)
