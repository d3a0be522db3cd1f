"""Fault detection and isolation: the regressor equations against the simulator, the
batch LS with PE monitoring, residual thresholds, sensor checks, end-to-end isolation."""

import dataclasses
import math

import numpy as np
import pytest

from dbc.messages import IsolatedFault
from ehfdi.evaluation import RunSpec, run_one
from service.config import ServiceConfig
from service.fdi import bls, regressors
from service.fdi.bls import WindowedLeastSquares
from service.fdi.monitor import FaultMonitor
from service.fdi.regressors import (
    C_BB1,
    C_BB2,
    C_BM,
    C_CM,
    C_DB1,
    C_DB2,
    C_DM,
    C_E1A,
    C_E2A,
    C_IA,
    C_MM,
    C_QA,
    C_QB1,
    C_QB2,
    C_ZA,
    C_ZB1,
    C_ZB2,
    C_ZM,
)
from service.fdi.sensors import StuckCheck
from sim_node.params import load_plant
from sim_node.simulator import Simulator


def _truth_rows(cfg: ServiceConfig, ctm: float = 1e-13, seconds: float = 2.0) -> np.ndarray:
    """Rows built from the simulator's TRUE states (velocity, spool, pressures)."""
    plant = load_plant()
    h = dataclasses.replace(plant.hydraulics, internal_leakage_m3_per_s_pa=ctm)
    sim = Simulator(dataclasses.replace(plant, hydraulics=h), 1)
    m = cfg.model
    rb = regressors.RegressorBuilder(
        a1=m.area_head_m2, a2=m.area_rod_m2, vh1=m.volume_head_m3, vh2=m.volume_rod_m3,
        ps=m.supply_pressure_pa, pr=m.return_pressure_pa, beta_n=m.bulk_modulus_pa.nominal,
        kq_n=m.flow_gain_m3_per_s_sqrt_pa.nominal, mass_n=40.0, damping_n=45.0, coulomb_n=52.0,
        force_scale_n=100.0, vc=0.005, lam=50.0, period_s=1e-3)
    rows = []
    for k in range(round(seconds / 1e-3)):
        s = sim.state
        rows.append(rb.update(s.position_m, s.p1_pa, s.p2_pa, s.velocity_m_per_s, s.spool))
        u = 0.3 * math.sin(2 * math.pi * 0.7 * k * 1e-3) - 20.0 * s.position_m
        sim.step(u)
    return np.array(rows)[300:]


def test_equations_hold_on_the_simulators_truth(cfg: ServiceConfig) -> None:
    """F1-F3 with the true parameters leave only filter-discretisation residue: a sign or
    factor error in any regressor would show as O(1) relative residuals."""
    ctm = 5e-12
    rows = _truth_rows(cfg, ctm)
    c = ctm / regressors.LEAK_SCALE  # beta = beta_n, so the scaled coefficient is C_tm / 1e-12
    a1, a2 = cfg.model.area_head_m2, cfg.model.area_rod_m2
    phi_i = (a1 - a2) * (-rows[:, C_E1A] / a2 + rows[:, C_E2A] / a1)
    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(x**2)))

    # measured with this set-up: F1 residue 3.4 % of its leakage term; chambers 0.33 % and
    # 0.80 % of the velocity term, 0.72 % and 1.0 % of the leakage term; a wrong sign or
    # factor anywhere would be O(100 %)
    r_a = rows[:, C_ZA] - (rows[:, C_QA] + c * phi_i)
    assert rms(r_a) < 0.1 * rms(c * phi_i)
    for z, b, q, d in ((C_ZB1, C_BB1, C_QB1, C_DB1), (C_ZB2, C_BB2, C_QB2, C_DB2)):
        r = rows[:, z] - (rows[:, b] + rows[:, q] + c * rows[:, d])
        assert rms(r) < 0.02 * rms(rows[:, b]) and rms(r) < 0.05 * rms(c * rows[:, d])


PE = {"leak": 1e-3, "chambers": 1e-4, "force": 5e-3}


def test_batch_ls_recovers_leakage_and_holds_without_excitation(cfg: ServiceConfig) -> None:
    rows = _truth_rows(cfg, 5e-12, 3.0)
    bls = WindowedLeastSquares(300, 300, 50, PE, 2.0, (cfg.model.area_head_m2, cfg.model.area_rod_m2))
    res = [r for r in (bls.push(row, k * 1e-3) for k, row in enumerate(rows)) if r is not None]
    fit = res[-1].leak["I"]
    # measured: 4.852 (-3.0 %) and theta_beta 0.9716 (-2.8 %); 1.5x
    assert fit.updated and fit.theta[1] == pytest.approx(5.0, rel=0.045)
    assert res[-1].chambers.theta[0] == pytest.approx(1.0, rel=0.045)
    # the axis at rest: no excitation, every window held with the reason
    still = WindowedLeastSquares(300, 300, 50, PE, 2.0, (cfg.model.area_head_m2, cfg.model.area_rod_m2))
    row = rows[0].copy()
    row[[C_QA, C_BB1, C_QB1, C_BB2, C_QB2]] = 0.0
    out = [still.push(row, k * 1e-3) for k in range(400)]
    last = [r for r in out if r is not None][-1]
    assert not last.leak["I"].updated and "low excitation" in last.decisions["leak_I"]


def _lstsq(phi: np.ndarray, z: np.ndarray, d: np.ndarray, inflation: float
           ) -> tuple[np.ndarray, np.ndarray, float, float, np.ndarray]:
    """Least squares with numpy: theta, sigma, rss, lambda_min of the scaled R, and the
    covariance of theta."""
    n, p = phi.shape
    theta, *_ = np.linalg.lstsq(phi, z, rcond=None)
    rss = float(np.sum((z - phi @ theta) ** 2))
    r = (phi / d).T @ (phi / d) / n
    cov = rss / (n - p) * np.linalg.inv(r) / n * inflation
    return (theta, np.sqrt(np.diag(cov)) / d, rss, float(np.linalg.eigvalsh(r)[0]),
            cov / np.outer(d, d))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_windowed_fits_equal_numpy_least_squares(seed: int) -> None:
    """The compiled window (block Grams summed, closed-form 2x2 fits, the 4x4 force fit)
    against numpy's lstsq on the same rows, at a window that wraps the ring buffer."""
    rng = np.random.default_rng(seed)
    n_rows, window, force_window, hop = 1700, 300, 1000, 50
    rows = rng.standard_normal((n_rows, regressors.N_COLS)) * bls.REF
    true_leak = rng.uniform(0.5, 3.0)
    rows[:, C_ZA] = rows[:, C_QA] * 0.9 + true_leak * rows[:, C_IA] + 0.01 * rng.standard_normal(n_rows)
    rows[:, C_ZM] = rows[:, [C_MM, C_BM, C_CM, C_DM]] @ [1.1, 0.9, 1.2, -0.5]
    rows[:, C_ZM] += 0.05 * rng.standard_normal(n_rows)
    ls = WindowedLeastSquares(window, force_window, hop, PE, 2.0, (1.0, 1.0))
    res = [r for r in (ls.push(row, k * 1e-3) for k, row in enumerate(rows)) if r is not None]
    assert len(res) == (n_rows - force_window) // hop + 1
    last = res[-1]
    short, long = rows[-window:], rows[-force_window:]
    for h, col in (("I", C_IA), ("E1", C_E1A), ("E2", C_E2A)):
        fit = last.leak[h]
        th, sd, rss, lam, cov = _lstsq(short[:, [C_QA, col]], short[:, C_ZA],
                                       bls.REF[[C_QA, col]], 2.0)
        assert fit.updated and fit.reason == "updated"
        np.testing.assert_allclose(fit.theta, th, rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(fit.sigma, sd, rtol=1e-6)
        assert fit.covariance == pytest.approx(cov[0, 1], rel=1e-6)
        assert fit.rss == pytest.approx(rss, rel=1e-6) and fit.lambda_min == pytest.approx(lam, rel=1e-9)
    assert last.best_leak == min(("I", "E1", "E2"), key=lambda h: last.leak[h].rss) == "I"
    assert last.leak["I"].theta[1] == pytest.approx(true_leak, abs=5 * last.leak["I"].sigma[1])
    c_i = last.leak["I"].theta[1]
    phi = np.vstack([short[:, [C_BB1, C_QB1]], short[:, [C_BB2, C_QB2]]])
    z = np.concatenate([short[:, C_ZB1] - c_i * short[:, C_DB1],
                        short[:, C_ZB2] - c_i * short[:, C_DB2]])
    th, sd, rss, lam, cov = _lstsq(phi, z, bls.REF[[C_BB1, C_QB1]], 2.0)
    np.testing.assert_allclose(last.chambers.theta, th, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(last.chambers.sigma, sd, rtol=1e-6)
    # the covariance behind the valve gain's standard deviation (docs/fdi.md)
    assert last.chambers.covariance == pytest.approx(cov[0, 1], rel=1e-6)
    assert last.chambers.lambda_min == pytest.approx(lam, rel=1e-9)
    cols = [C_MM, C_BM, C_CM, C_DM]
    th, sd, rss, lam, _ = _lstsq(long[:, cols], long[:, C_ZM], bls.REF[cols], 2.0)
    np.testing.assert_allclose(last.force.theta, th, rtol=1e-7)
    np.testing.assert_allclose(last.force.sigma, sd, rtol=1e-6)
    assert last.force.rss == pytest.approx(rss, rel=1e-6)
    assert last.force.lambda_min == pytest.approx(lam, rel=1e-9)
    np.testing.assert_allclose(last.force.theta, [1.1, 0.9, 1.2, -0.5], rtol=0.05)
    with pytest.raises(ValueError, match="whole multiples of the hop"):
        WindowedLeastSquares(320, 1000, 50, PE, 2.0, (1.0, 1.0))


def test_stuck_check() -> None:
    st = StuckCheck(30)
    assert all(st.step((k * 1e-6, 1e6 + k * 1e3, 2e6 - k * 1e3), True) is None for k in range(100))
    hits = [st.step((k * 1e-6, 1e6, 2e6 + k), True) for k in range(40)]
    assert hits[-1] == 1 and hits[10] is None
    # standing still, a constant reading is no fault
    assert all(st.step((0.0, 1e6, 2e6), False) is None for _ in range(100))


def test_pressure_bias_jump_is_isolated_to_the_right_sensor(cfg: ServiceConfig) -> None:
    mon = FaultMonitor(cfg.fdi, cfg.model, 1e-3)
    sim = Simulator(load_plant(), 1)
    for k in range(3000):  # the step at 2.5 s, after the start's quiet 2 s
        s = sim.measure()
        p2 = s.p2_pa - (2e5 if k >= 2500 else 0.0)
        u = 0.2 * math.sin(k * 3e-3)  # the command acting over this period
        mon.step(k * 1e-3, s.position_m, s.p1_pa, p2, sim.state.velocity_m_per_s, u)
        sim.step(u)
    st = mon.status("adaptive")
    assert st.isolated is IsolatedFault.P2_SENSOR_BIAS and st.detection_time_s == pytest.approx(2.5)
    # measured -1.908e5 (-4.6 %): the one-sample jump carries two samples' 5 kPa noise
    # (7 kPa sd, 3.5 % of the step) and the model's change over the sample
    assert st.size == pytest.approx(-2e5, rel=0.1)


# Detection delays [s] measured with seeds 1-5 (this test: seed 3 = the first value): L1
# 0.599 (0.399-0.599), C1 0.799 (0.599-0.799), E1 0.399 (0.199-0.399), S1 0.000 (all: the
# step is seen in its own sample), S3 1.526 (1.522-1.539), S4 0.030 (0.029-0.030). Bounds
# 1.5x the largest, except where the former bound was already tighter and above this
# seed's value (S3 2.0); S1 one sample. (The leakages take 0.4-0.6 s, not the 0.15-0.2 s a
# one-path fit alone would, because the healthy leakages of all three paths at once bound
# what the one-path fits may read, and the parameter faults wait for settled fits:
# docs/fdi.md, "Healthy leakages together".)
@pytest.mark.slow
@pytest.mark.parametrize(
    ("scenario", "expected", "max_delay_s"),
    [("L1", "INTERNAL_LEAKAGE", 0.9), ("C1", "CONTAMINATION_AIR", 1.2), ("E1", "EXTERNAL_LEAKAGE_1", 0.6),
     ("S1", "P1_SENSOR_BIAS", 0.001), ("S3", "POSITION_SENSOR_DRIFT", 2.0), ("S4", "P1_SENSOR_STUCK", 0.045)],
)
def test_catalogue_faults_are_detected_and_isolated(scenario: str, expected: str, max_delay_s: float) -> None:
    out = run_one(RunSpec(scenario, 3, duration_s=10.5))
    a = out.variants["adaptive"]
    assert a.detected_s is not None and 0.0 <= a.detected_s - 8.0 <= max_delay_s
    assert a.isolated_as == expected


@pytest.mark.slow
@pytest.mark.parametrize(
    ("scenario", "onset_s", "expected"),
    [("L1", 3.0, "INTERNAL_LEAKAGE"), ("L1", 2.75, "INTERNAL_LEAKAGE"),
     ("L1", 5.0, "INTERNAL_LEAKAGE"), ("C1", 3.0, "CONTAMINATION_AIR")],
)
def test_a_window_straddling_the_onset_isolates_nothing(tmp_path, scenario: str, onset_s: float,
                                                         expected: str) -> None:
    """At these phases of the reference the chambers' fit of the windows that straddle a
    leakage step gave a bulk modulus of 0.1-2 % of nominal, or a low flow gain: isolated as
    air (and safe-stopped) or valve gain loss before the parameter-fault isolation waited
    for fresh fits of windows wholly after the first abnormal one (scripts/onset_sweep.py)."""
    import yaml

    from ehfdi.scenario import scenario_dir

    sc = yaml.safe_load((scenario_dir() / f"{scenario}.yaml").read_text())
    sc["faults"][0]["onset_s"] = onset_s
    path = tmp_path / f"{scenario}.yaml"
    path.write_text(yaml.safe_dump(sc))
    out = run_one(RunSpec(str(path), 1, duration_s=onset_s + 2.5))
    a = out.variants["adaptive"]
    # measured (seeds 1-3): detection 0.199-0.449 s after the onset for L1, 0.649-0.749 s
    # for C1; isolation 0.849-1.099 s (L1), 0.649-0.749 s (C1). Bounds 1.1 / 1.5 s: 1.5x,
    # 1.4x the largest
    assert a.detected_s is not None and 0.0 <= a.detected_s - onset_s <= 1.1
    assert a.isolated_as == expected
    assert a.isolation_s is not None and a.isolation_s - onset_s <= 1.5


@pytest.mark.slow
def test_no_false_alarm_on_healthy_runs_and_adaptive_beats_fixed() -> None:
    """Both variants run the same detectors; only the residuals' thresholds differ. Healthy:
    neither alarms, the residuals included. L1: the batch-LS component test detects it in
    both alike. A 1e-11 leak with the loop independent of the decisions (no accommodation):
    the adaptive residuals alone see it within 0.9 s (measured 0.61 s), the worst-case ones
    not at all (bisection: 7.8e-12 against 1.24e-11, scripts/bisect_leak.py)."""
    for seed in (11, 12):
        h = run_one(RunSpec("healthy", seed))
        assert all(v.detected_s is None and v.residual_alarm_s is None for v in h.variants.values())
    l1 = run_one(RunSpec("L1", 4, duration_s=10.0))
    a, f = l1.variants["adaptive"], l1.variants["fixed"]
    assert a.detected_by == f.detected_by == "component"
    assert a.detected_s == f.detected_s and a.detected_s is not None
    assert a.isolated_as == f.isolated_as == "INTERNAL_LEAKAGE"
    big = run_one(RunSpec("L1", 4, duration_s=10.0, magnitude=1e-11, accommodation=False))
    a, f = big.variants["adaptive"], big.variants["fixed"]
    assert a.residual_alarm_s is not None and 8.0 < a.residual_alarm_s < 8.6 + 0.3
    assert f.residual_alarm_s is None


@pytest.mark.slow
def test_ehfdi_evaluate_writes_json_and_markdown(tmp_path, capsys) -> None:
    from ehfdi.cli.main import main as ehfdi

    out, md = tmp_path / "e.json", tmp_path / "e.md"
    scenario = tmp_path / "s1_early.yaml"
    scenario.write_text("name: s1_early\nduration_s: 3.0\nfaults: [{id: S1, onset_s: 2.0}]\n")
    code = ehfdi(["evaluate", "--scenarios", f"healthy,{scenario}", "--runs", "2",
                  "--duration", "3", "--jobs", "2", "--json", str(out), "--markdown", str(md)])
    assert code == 0
    import json

    doc = json.loads(out.read_text())
    s1 = doc["summary"]["s1_early"]["adaptive"]
    for key in ("runs", "detection_rate", "delay_median_s", "delay_max_s", "isolation_accuracy",
                "false_alarms"):
        assert key in s1
    assert s1["runs"] == 2 and s1["detection_rate"] == 1.0 and s1["isolation_accuracy"] == 1.0
    assert doc["summary"]["healthy"]["fixed"]["false_alarms"] == 0
    assert "| s1_early | adaptive | 2 | 100% |" in md.read_text()
    assert ehfdi(["evaluate", "--scenarios", "nope", "--runs", "1"]) == 2
