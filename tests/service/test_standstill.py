"""The standstill tests of commissioning in closed loop against the simulator, and their
analysis against the simulator's truth (docs/standstill_tests.md, "Tolerances")."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import fsolve

from ehfdi.evaluation import draw_plant
from service.commissioning.standstill import (
    ABORTED,
    DONE,
    StandstillSample,
    StandstillTests,
    hydraulic_null,
    replay_phases,
)
from service.commissioning.standstill_analysis import StandstillResults, analyse
from service.commissioning.standstill_config import (
    ApproachConfig,
    GuardConfig,
    StandstillConfig,
    StopTestsConfig,
)
from service.config import ModelConfig, load_service_config
from sim_node.params import PlantConfig, PlantOverrides, load_plant, to_array
from sim_node.plant import effective_bulk_modulus, rhs
from sim_node.simulator import Simulator

#: tolerances (their reasons: docs/standstill_tests.md, "Tolerances")
BULK_FIT_TOL = 0.03  # oil-and-air fit of beta(p), relative, over the pressures the sweeps covered
BULK_BIN_TOL = 0.07  # per-bin beta, relative, bins whose data lie above 0.6 MPa
BULK_LOW_BIN_TOL = 0.15  # the lowest bin (below 0.6 MPa: beta varies steeply across it)
AIR_TOL = 0.001  # air fraction, absolute
CONDUCTANCE_TOL = 0.2  # each edge's underlap conductance, relative to the truth's k_u
WIDTH_TOL = 0.15  # underlap width, relative
NULL_TOL = 1.0e-3  # hydraulic null command, absolute (truth 0)
EQUILIBRIUM_TOL_PA = 6.0e4  # settled staircase pressures against the true equilibrium
CRITICAL_CONDUCTANCE_MAX = 1.0e-10  # a critical-centre valve: no underlap found


def _model_with_flow_gain(plant: PlantConfig) -> ModelConfig:
    """The service's model as after identification: its flow gain the axis's own (the
    standstill analysis takes the identified gain; its error goes straight into beta)."""
    m = load_service_config().model
    kq = plant.valve.flow_gain_1_m3_per_s_sqrt_pa
    b = m.flow_gain_m3_per_s_sqrt_pa
    return dataclasses.replace(m, flow_gain_m3_per_s_sqrt_pa=dataclasses.replace(
        b, nominal=kq, min=min(b.min, kq), max=max(b.max, kq)))


def run_tests(plant: PlantConfig, model: ModelConfig, config: StandstillConfig, seed: int,
              limit_s: float = 60.0, tamper: int | None = None, supply: bool = False
              ) -> tuple[list[StandstillSample], list[str], StandstillTests]:
    """The sequence in closed loop, the command computed from the sample at t_k acting one
    period later (ehfdi/harness.py); ``tamper``: that sample's reading is NaN; ``supply``:
    log the supply transducer's reading too."""
    sim = Simulator(plant, seed)
    tests = StandstillTests(config, model)
    pending = 0.0
    samples: list[StandstillSample] = []
    phases: list[str] = []
    while sim.t_s < limit_s:
        r = sim.measure()
        p1 = math.nan if tamper == sim.k else r.p1_pa
        u = tests.step(sim.t_s, r.position_m, p1, r.p2_pa)
        samples.append(StandstillSample(sim.t_s, r.position_m, p1, r.p2_pa, u,
                                        sim.supply_reading_pa() if supply else None))
        phases.append(tests.phase)
        if u is None or tests.phase == ABORTED:
            break
        sim.step(pending)
        pending = u
    return samples, phases, tests


@dataclasses.dataclass
class Case:
    plant: PlantConfig
    model: ModelConfig
    samples: list[StandstillSample]
    phases: list[str]
    tests: StandstillTests
    results: StandstillResults


def _case(overrides: PlantOverrides, seed: int) -> Case:
    plant = load_plant().with_overrides(overrides)
    model = _model_with_flow_gain(plant)
    cfg = StandstillConfig()
    samples, phases, tests = run_tests(plant, model, cfg, seed)
    return Case(plant, model, samples, phases, tests, analyse(cfg, model, samples))


DRAWN = {  # seed: (underlap flow gain, underlap width, air fraction)
    3: (9.0e-10, 0.03, 0.003),
    7: (1.8e-9, 0.012, 0.005),
}


@pytest.fixture(scope="module")
def datasheet() -> Case:
    return _case(PlantOverrides(), 1)


@pytest.fixture(scope="module", params=sorted(DRAWN))
def drawn(request: pytest.FixtureRequest) -> Case:
    seed = request.param
    ku, width, air = DRAWN[seed]
    ov = dataclasses.replace(draw_plant(seed), underlap_flow_gain_m3_per_s_sqrt_pa=ku,
                             underlap_width=width, air_fraction=air)
    return _case(ov, seed)


def _true_beta(plant: PlantConfig, p_pa: float) -> float:
    return float(effective_bulk_modulus(p_pa, plant.hydraulics.bulk_modulus_pa,
                                        plant.realism.air_fraction))


def _check_bulk(case: Case) -> None:
    b = case.results.bulk
    assert b is not None
    assert len(b.pressure_pa) >= 10  # the sweeps cover most of 0 ... P_s
    for p, beta in zip(b.pressure_pa, b.bulk_modulus_pa, strict=True):
        tol = BULK_BIN_TOL if p > 6.0e5 else BULK_LOW_BIN_TOL
        assert beta == pytest.approx(_true_beta(case.plant, p), rel=tol), p
    covered = [p for p in (3.0e5, 5.0e5, 1.0e6, 2.0e6, 4.0e6, 6.0e6)
               if min(b.pressure_pa) - 1.0e5 <= p <= max(b.pressure_pa) + 1.0e5]
    assert len(covered) >= 4
    for p in covered:  # where the sweeps had rows (outside it the law is extrapolated)
        fitted = b.at(p)
        assert fitted is not None
        assert fitted == pytest.approx(_true_beta(case.plant, p), rel=BULK_FIT_TOL), p
    assert b.air_fraction == pytest.approx(case.plant.realism.air_fraction, abs=AIR_TOL)


def _true_equilibrium(plant: PlantConfig, x_m: float, u: float, guess: tuple[float, float]
                      ) -> tuple[float, float]:
    """The chamber pressures where the plant's dP1/dt = dP2/dt = 0, rod still at x, spool
    at u (ports blocked by the stop)."""
    p = to_array(plant)

    def f(y: np.ndarray) -> list[float]:
        d = rhs(x_m, 0.0, y[0] * 1e6, y[1] * 1e6, u, 0.0, u, 0.0, p)
        return [d[2] * 1e-6, d[3] * 1e-6]
    sol = fsolve(f, [guess[0] * 1e-6, guess[1] * 1e-6], xtol=1e-12)
    return float(sol[0] * 1e6), float(sol[1] * 1e6)


def test_datasheet_plant_sequence_and_bulk_modulus(datasheet: Case) -> None:
    assert datasheet.tests.phase == DONE, datasheet.tests.abort_reason
    assert datasheet.samples[-1].t_s < 40.0  # the whole sequence well under a minute
    assert datasheet.results.stall_position_m == pytest.approx(0.1, abs=1e-3)
    _check_bulk(datasheet)


def test_datasheet_plant_has_no_underlap(datasheet: Case) -> None:
    nm = datasheet.results.null_map
    assert nm is not None
    found = [nm.conductance_pa_m3_per_s_sqrt_pa, nm.conductance_at_m3_per_s_sqrt_pa,
             nm.conductance_pb_m3_per_s_sqrt_pa, nm.conductance_bt_m3_per_s_sqrt_pa]
    assert all(g is not None and g < CRITICAL_CONDUCTANCE_MAX for g in found)
    # the staircase never brings P1 - P2 through zero with the rod held; the fitted valve
    # (critical lands, no underlap) has its null at 0
    assert nm.pressure_crossing_command is None
    assert any(r.parameter == "pressure_crossing_command" for r in datasheet.results.refusals)
    assert nm.hydraulic_null_command is not None
    assert abs(nm.hydraulic_null_command) < NULL_TOL


def test_drawn_plants_bulk_modulus(drawn: Case) -> None:
    assert drawn.tests.phase == DONE, drawn.tests.abort_reason
    _check_bulk(drawn)


def test_drawn_plants_null_map(drawn: Case) -> None:
    nm = drawn.results.null_map
    assert nm is not None
    ku = drawn.plant.realism.underlap_flow_gain_m3_per_s_sqrt_pa
    for g in (nm.conductance_pa_m3_per_s_sqrt_pa, nm.conductance_at_m3_per_s_sqrt_pa,
              nm.conductance_pb_m3_per_s_sqrt_pa, nm.conductance_bt_m3_per_s_sqrt_pa):
        assert g == pytest.approx(ku, rel=CONDUCTANCE_TOL)
    assert nm.underlap_width == pytest.approx(drawn.plant.realism.underlap_width, rel=WIDTH_TOL)
    assert nm.hydraulic_null_command is not None
    assert abs(nm.hydraulic_null_command) < NULL_TOL
    stop = drawn.results.stall_position_m
    assert stop is not None
    checked = 0
    for u, p1, p2, settled in zip(nm.commands, nm.p1_pa, nm.p2_pa, nm.settled, strict=True):
        if not settled:
            continue
        e1, e2 = _true_equilibrium(drawn.plant, stop, u, (p1, p2))
        assert p1 == pytest.approx(e1, abs=EQUILIBRIUM_TOL_PA)
        assert p2 == pytest.approx(e2, abs=EQUILIBRIUM_TOL_PA)
        checked += 1
    assert checked >= 2


def test_decay_signatures(drawn: Case) -> None:
    decay = drawn.results.decay
    assert len(decay) == len(StandstillConfig().decay.decay_positions_m)
    for d, x in zip(decay, StandstillConfig().decay.decay_positions_m, strict=True):
        assert d.position_m == pytest.approx(x, abs=0.01)
        assert d.dload_dt_pa_per_s == pytest.approx(d.dp1_dt_pa_per_s - d.dp2_dt_pa_per_s,
                                                    rel=1e-6, abs=1.0)
        assert all(math.isfinite(float(v)) for v in dataclasses.astuple(d))


def test_results_as_dict_is_plain(drawn: Case) -> None:
    def plain(v: object) -> bool:
        if isinstance(v, dict):
            return all(isinstance(k, str) and plain(x) for k, x in v.items())
        if isinstance(v, list):
            return all(plain(x) for x in v)
        return v is None or type(v) in (float, int, str, bool)
    assert plain(drawn.results.as_dict())


def test_phases_recovered_from_samples(drawn: Case) -> None:
    cfg = StandstillConfig()
    assert replay_phases(cfg, drawn.model, drawn.samples) == drawn.phases
    k = next(i for i, p in enumerate(drawn.phases) if p.startswith("null_map"))
    s = drawn.samples[k]
    assert s.command is not None
    bad = [*drawn.samples[:k], dataclasses.replace(s, command=s.command + 0.01)]
    with pytest.raises(ValueError, match=f"sample {k}"):
        replay_phases(cfg, drawn.model, bad)


def _short(config: StandstillConfig, tamper: int | None = None
           ) -> tuple[list[StandstillSample], StandstillTests]:
    plant = load_plant()
    samples, _, tests = run_tests(plant, _model_with_flow_gain(plant), config, 5, limit_s=6.0,
                                  tamper=tamper)
    return samples, tests


def test_guard_approach_timeout() -> None:
    samples, tests = _short(StandstillConfig(approach=ApproachConfig(approach_timeout_s=0.5)))
    assert tests.phase == ABORTED
    assert tests.abort_reason is not None and "timeout" in tests.abort_reason
    assert samples[-1].command == 0.0
    assert tests.step(samples[-1].t_s + 1e-3, 0.0, 1e6, 1e6) == 0.0  # held after abort


def test_guard_approach_stroke() -> None:
    _, tests = _short(StandstillConfig(approach=ApproachConfig(approach_max_stroke_m=0.03)))
    assert tests.phase == ABORTED
    assert tests.abort_reason is not None and "stroke" in tests.abort_reason


def test_guard_too_much_motion() -> None:
    # the stop gives a little as the pressures sweep: a motion limit below that aborts
    _, tests = _short(StandstillConfig(guards=GuardConfig(max_test_motion_m=2.0e-5)))
    assert tests.phase == ABORTED
    assert tests.abort_reason is not None and "moved" in tests.abort_reason
    assert tests.stall_position_m is not None


def test_guard_out_of_range_reading() -> None:
    samples, tests = _short(StandstillConfig(), tamper=200)
    assert tests.phase == ABORTED and len(samples) == 201
    assert tests.abort_reason == "a reading is not finite"


def test_hydraulic_null_interpolates_nearest_crossing() -> None:
    assert hydraulic_null([0.01, 0.0, -0.01], [2e6, 1e5, -3e5]) == pytest.approx(-0.0025)
    assert hydraulic_null([0.01, 0.0], [2e6, 1e5]) is None


def test_config_sections_and_their_checks() -> None:
    from dbc.config_io import from_mapping
    flat = from_mapping(StandstillConfig, {"hold_force_n": 250.0, "end_stop_side": -1}, source="t")
    assert flat.stop.hold_force_n == 250.0 and flat.end_stop_side == -1
    with pytest.raises(ValueError):
        StopTestsConfig(null_map_commands=(0.1,))
    with pytest.raises(ValueError):
        StandstillConfig(end_stop_side=0)


def test_rod_side_stop_measures_beta_and_refuses_the_null_map() -> None:
    # at the rod-side stop the null's pressures pull the rod off (A1 > A2): the staircase
    # ends after its first steps, and the analysis says so rather than fit them
    ov = PlantOverrides(underlap_flow_gain_m3_per_s_sqrt_pa=1.8e-9, air_fraction=0.005)
    plant = load_plant().with_overrides(ov)
    model = _model_with_flow_gain(plant)
    cfg = StandstillConfig(end_stop_side=-1)
    samples, _, tests = run_tests(plant, model, cfg, 2)
    assert tests.phase == DONE, tests.abort_reason
    assert tests.stall_position_m == pytest.approx(-0.1, abs=1e-3)
    res = analyse(cfg, model, samples)
    assert res.bulk is not None and res.bulk.oil_bulk_modulus_pa is not None
    assert res.bulk.oil_bulk_modulus_pa == pytest.approx(2.0e8, rel=BULK_FIT_TOL)
    assert res.bulk.air_fraction == pytest.approx(0.005, abs=AIR_TOL)
    assert res.null_map is not None and res.null_map.conductance_pa_m3_per_s_sqrt_pa is None
    assert {r.parameter for r in res.refusals} >= {"pressure_crossing_command",
                                                    "underlap conductances",
                                                    "hydraulic_null_command"}
