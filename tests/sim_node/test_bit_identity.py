"""With every realism effect off (the shipped config/plant.yaml), the simulator is bit-identical
to the code before the realism was added (commit dcbdd08).

``data/baseline_dcbdd08.npz`` was written by this file's ``record`` with that code, before any
change: the true state after every period and every sensor reading of 3 s of one seeded run
with a fixed command sequence (sines, saturated bangs into an end stop, a NaN command,
position feedback through the readings) and a fault schedule (leakage step, bulk-modulus ramp,
valve-gain ramp then clear, P1 bias), plus the right-hand side and one integrated period at
64 random states. To reproduce it from that commit (without touching the work tree):

    mkdir /tmp/base && git archive dcbdd08 | tar -x -C /tmp/base
    cp tests/sim_node/test_bit_identity.py /tmp/base/tests/sim_node/
    cd /tmp/base && PYTHONPATH=/tmp/base NUMBA_CACHE_DIR=/tmp/base/.nb \
        /work/main/.venv/bin/python tests/sim_node/test_bit_identity.py /tmp/base/b.npz

(the result equals this file array for array; the recording uses only calls that exist in
both versions).
"""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from dbc.messages import FaultKind
from sim_node.faults import FaultSpec, ScheduledFault
from sim_node.params import PlantConfig, load_plant, to_array
from sim_node.plant import integrate_period, rhs
from sim_node.simulator import Simulator

DATA = Path(__file__).resolve().parent / "data" / "baseline_dcbdd08.npz"
SEED = 11
PERIODS = 3000
N_OLD_PARAMS = 26  # the packed vector's length at dcbdd08; new slots are appended after it


def _schedule() -> tuple[ScheduledFault, ...]:
    return (
        ScheduledFault(FaultSpec(FaultKind.INTERNAL_LEAKAGE, 5e-12), 1.5),
        ScheduledFault(FaultSpec(FaultKind.VALVE_GAIN, 0.6, 0.5), 1.8, 2.6),
        ScheduledFault(FaultSpec(FaultKind.BULK_MODULUS, 0.6e8, 0.3), 2.2),
        ScheduledFault(FaultSpec(FaultKind.P1_BIAS, 2e5), 2.5),
    )


def _command(k: int, position_reading_m: float) -> float:
    t = k * 1e-3
    if k == 1000:
        return math.nan
    if t < 0.5:
        return 0.3 * math.sin(2 * math.pi * 2.0 * t)
    if t < 0.9:
        return 1.5  # saturated: into the + end stop
    if t < 1.2:
        return -1.5
    ref = 0.03 * math.sin(2 * math.pi * 0.8 * t)
    return 30.0 * (ref - position_reading_m) + 0.1 * math.sin(2 * math.pi * 7.0 * t)


def run(plant: PlantConfig, query_supply: bool = False) -> dict[str, np.ndarray]:
    """The recorded quantities of the fixed run (see the module docstring). ``query_supply``:
    also read the supply transducer every period (a later addition; not in the recording)."""
    sim = Simulator(plant, SEED, _schedule())
    readings = np.empty((PERIODS, 3))
    states = np.empty((PERIODS + 1, 6))
    packed = np.empty((PERIODS, N_OLD_PARAMS))
    for k in range(PERIODS):
        states[k] = sim._y
        r = sim.measure()
        readings[k] = (r.position_m, r.p1_pa, r.p2_pa)
        packed[k] = np.asarray(sim.params)[:N_OLD_PARAMS]
        if query_supply:
            sim.supply_reading_pa()
        sim.step(_command(k, r.position_m))
    states[PERIODS] = sim._y
    rng = np.random.default_rng(2024)
    p = to_array(plant)
    lo = np.array([-0.105, -0.4, -2e3, -2e3, -1.0, -100.0])
    hi = np.array([0.105, 0.4, 8.2e6, 8.2e6, 1.0, 100.0])
    ys = lo + (hi - lo) * rng.random((64, 6))
    us = rng.uniform(-1.0, 1.0, 64)
    fs = rng.uniform(-60.0, 60.0, 64)
    derivs = np.array([rhs(*y, u, f, p) for y, u, f in zip(ys, us, fs, strict=True)])
    stepped = ys.copy()
    for i in range(64):
        integrate_period(stepped[i], us[i], fs[i], p, 1e-3, 10)
    # only the packed values that changed (the vector is constant between fault events)
    changes = np.nonzero(np.any(np.diff(packed, axis=0) != 0.0, axis=1))[0] + 1
    keep = np.concatenate(([0], changes))
    return {"readings": readings, "states": states, "packed_k": keep, "packed": packed[keep],
            "rhs_states": ys, "rhs_u": us, "rhs_f": fs, "rhs": derivs, "period": stepped}


def _assert_equal_to_baseline(got: dict[str, np.ndarray]) -> None:
    want = np.load(DATA)
    # the random states are drawn identically (the generator is numpy's, not ours)
    for name in ("rhs_states", "rhs_u", "rhs_f"):
        assert np.array_equal(got[name], want[name]), name
    for name in ("readings", "states", "packed_k", "packed", "rhs", "period"):
        g, w = got[name], want[name]
        assert g.shape == w.shape, name
        bad = np.argwhere(g != w)
        if bad.size:
            at = tuple(bad[0])
            pytest.fail(f"{name}: {len(bad)} differences, the first at {at}: {g[at]!r} != {w[at]!r}")


def test_all_off_is_bit_identical_to_the_recorded_baseline(plant: PlantConfig) -> None:
    _assert_equal_to_baseline(run(plant))


def test_reading_the_supply_transducer_changes_nothing_else(plant: PlantConfig) -> None:
    """Its noise comes from a stream of its own: the other draws are untouched."""
    _assert_equal_to_baseline(run(plant, query_supply=True))


def test_off_spelled_out_is_off(plant: PlantConfig) -> None:
    """Every effect at its "off" magnitude with its other parameters changed, and overrides
    equal to the file's values: still the reference model, bit for bit."""
    from sim_node.params import PlantOverrides

    off = PlantOverrides(
        valve_natural_frequency_rad_per_s=628.0, valve_damping_ratio=0.7,
        coulomb_friction_n=52.0, static_friction_n=52.0, stribeck_velocity_m_per_s=0.02,
        external_leakage_1_m3_per_s_pa=0.0, external_leakage_2_m3_per_s_pa=0.0,
        supply_pressure_pa=7.0e6, supply_droop_pa_per_m3_per_s=0.0, supply_ripple_pa=0.0,
        supply_ripple_hz=225.0, underlap_flow_gain_m3_per_s_sqrt_pa=0.0, underlap_width=0.1,
        air_fraction=0.0, load_force_n=0.0, load_force_amplitude_n=0.0, load_force_period_s=3.0,
        pressure_sensor_lag_s=0.0, position_noise_std_m=1e-6, pressure_noise_std_pa=5e3,
    )
    _assert_equal_to_baseline(run(plant.with_overrides(off)))


def record(path: Path = DATA) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **run(load_plant()))


if __name__ == "__main__":
    record(Path(sys.argv[1]) if len(sys.argv) > 1 else DATA)
    print(f"wrote {DATA if len(sys.argv) == 1 else sys.argv[1]}")
