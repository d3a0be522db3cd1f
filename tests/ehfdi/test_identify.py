"""``ehfdi identify``: a seeded simulated axis whose parameters are off the reference's is
identified from its commissioning run; logs that are too short or do not move are refused
with one line naming why; the valve's dynamics come from a CiA 408 log's spool readings."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.linalg import expm

from ehfdi.cli.main import main as ehfdi
from ehfdi.demo import run_scenario
from ehfdi.scenario import load_scenario
from service.trajectory import TrajectoryConfig
from sim_node.params import PlantOverrides

#: the test axis: mass, bulk modulus, flow gain and internal leakage all off the reference
TRUTH = PlantOverrides(mass_kg=50.0, bulk_modulus_pa=2.4e8, flow_gain_factor=1.05,
                       internal_leakage_m3_per_s_pa=2e-13)
KQ_REFERENCE = 8.91e-8  # config/plant.yaml's flow gain, times the factor above


@pytest.fixture(scope="module")
def commissioning_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("identify")
    sc = dataclasses.replace(load_scenario("commissioning"), plant=TRUTH)
    run_scenario(sc, record=d / "run.mcap")
    return d / "run.mcap"


@pytest.fixture(scope="module")
def identified(commissioning_log: Path) -> dict[str, dict[str, float]]:
    out = commissioning_log.parent / "id.yaml"
    assert ehfdi(["identify", str(commissioning_log), "--out", str(out)]) == 0
    return yaml.safe_load(out.read_text())["model"]  # type: ignore[no-any-return]


@pytest.mark.parametrize(("scenario", "code", "words"), [
    ("healthy", 0, "no alarm"),
    ("L1", 1, "LEAKAGE / INTERNAL_LEAKAGE"),  # the control: validation can fail
])
def test_validation_on_a_second_log_of_the_same_axis(
        commissioning_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        scenario: str, code: int, words: str) -> None:
    other = tmp_path / "other.mcap"
    run_scenario(dataclasses.replace(load_scenario(scenario), plant=TRUTH, seed=2), record=other)
    capsys.readouterr()
    assert ehfdi(["identify", str(commissioning_log), "--out", str(tmp_path / "id.yaml"),
                  "--validate", str(other)]) == code
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("validation on other.mcap") and words in line


def test_the_flow_parameters_within_the_goals_and_the_truth_inside_the_sets(
        identified: dict[str, dict[str, float]]) -> None:
    truth = {"bulk_modulus_pa": 2.4e8, "flow_gain_m3_per_s_sqrt_pa": 1.05 * KQ_REFERENCE,
             "internal_leakage_m3_per_s_pa": 2e-13, "mass_kg": 50.0}
    for key, value in truth.items():
        entry = identified[key]
        assert entry["min"] <= value <= entry["max"], (key, entry)
    assert identified["bulk_modulus_pa"]["nominal"] == pytest.approx(2.4e8, rel=0.05)
    assert identified["flow_gain_m3_per_s_sqrt_pa"]["nominal"] == pytest.approx(
        1.05 * KQ_REFERENCE, rel=0.05)
    assert abs(identified["internal_leakage_m3_per_s_pa"]["nominal"] - 2e-13) <= 1e-13
    assert identified["mass_kg"]["nominal"] == pytest.approx(50.0, rel=0.05)


def test_several_logs_and_the_report(commissioning_log: Path, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    """Two logs of the axis (the commissioning run and a healthy sine) identified together;
    the report has every equation's fit, every parameter against the config's set, and the
    residual figure."""
    sine = tmp_path / "sine.mcap"
    run_scenario(dataclasses.replace(load_scenario("healthy"), plant=TRUTH, seed=3), record=sine)
    out, report = tmp_path / "id.yaml", tmp_path / "report"
    assert ehfdi(["identify", str(commissioning_log), str(sine), "--out", str(out),
                  "--report", str(report)]) == 0
    model = yaml.safe_load(out.read_text())["model"]
    assert model["mass_kg"]["nominal"] == pytest.approx(50.0, rel=0.05)
    assert model["bulk_modulus_pa"]["nominal"] == pytest.approx(2.4e8, rel=0.05)
    assert "from run.mcap, sine.mcap" in out.read_text().splitlines()[0]
    text = (report / "report.md").read_text()
    for row in ("| F1 flow balance |", "| F2+F3 chambers |", "| F4 force |",
                "| mass_kg | ", "| flow_gain_land_1 |", "[30, 60] | yes |"):
        assert row in text, row
    assert (report / "residuals.png").stat().st_size > 10_000
    assert "valve dynamics: the logs carry no spool reading" in capsys.readouterr().out


def test_the_supply_readings_in_force_at_each_sample(commissioning_log: Path) -> None:
    """The rows use the node's SUPPLY_DATA readings as the live service does (every 10 ms,
    the latest at or before each sample)."""
    from ehfdi.cli.identify import read_identification_log

    read = read_identification_log(commissioning_log)
    assert not isinstance(read, str)
    supply = read.samples["supply_pa"]
    assert supply.size == read.samples["t_s"].size
    measured = supply[np.isfinite(supply)]
    assert measured.size >= supply.size - 20  # the first reading comes within 10 ms
    assert np.all(np.abs(measured - 7.0e6) < 5e4)  # the set point, noise and resolution
    assert np.unique(measured).size > 5  # readings (1 kPa resolution), not one value held


def _run(tmp_path: Path, duration_s: float, trajectory: TrajectoryConfig) -> Path:
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=duration_s,
                             trajectory=trajectory)
    log = tmp_path / "run.mcap"
    run_scenario(sc, record=log)
    return log


def test_a_log_too_short_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = _run(tmp_path, 5.0, TrajectoryConfig())
    assert ehfdi(["identify", str(log), "--out", str(tmp_path / "id.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "needs at least 10 s" in err
    assert not (tmp_path / "id.yaml").exists()


def test_a_log_without_excitation_is_refused_naming_the_parameters(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = _run(tmp_path, 12.0, TrajectoryConfig(amplitude_m=0.0))  # the axis held at 0
    assert ehfdi(["identify", str(log), "--out", str(tmp_path / "id.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "not identifiable" in err
    assert "bulk_modulus_pa: excitation" in err and "mass_kg: excitation" in err
    assert not (tmp_path / "id.yaml").exists()


def _zoh_spool(omega: float, zeta: float, period_s: float, u: np.ndarray, delay: int
               ) -> np.ndarray:
    """x'' = w^2 (u - x) - 2 zeta w x' with u held over each period and applied ``delay``
    periods late: the reading at the start of every period."""
    a = np.array([[0.0, 1.0, 0.0], [-omega**2, -2 * zeta * omega, omega**2], [0.0, 0.0, 0.0]])
    e = expm(a * period_s)
    state = np.zeros(2)
    y = np.zeros(u.size)
    for k in range(u.size):
        y[k] = state[0]
        uk = u[k - delay] if k >= delay else 0.0
        state = e[:2, :2] @ state + e[:2, 2] * uk
    return y


@pytest.mark.parametrize(("omega", "zeta", "delay"), [(628.0, 0.7, 1), (420.0, 0.55, 2),
                                                      (790.0, 0.88, 0)])
def test_the_valve_fit_recovers_a_zero_order_hold_second_order_spool(
        omega: float, zeta: float, delay: int) -> None:
    """The fit's derivation checked numerically: a spool simulated by the exact matrix
    exponential, read with a 14-bit quantisation, over a random setpoint (the loop's)."""
    from service.commissioning.identify import identify_valve

    rng = np.random.default_rng(4)
    u = np.repeat(rng.normal(0.0, 0.05, 2000), 5)  # held 5 ms: content below ~100 Hz
    y = np.round(_zoh_spool(omega, zeta, 1e-3, u, delay) * 16384) / 16384
    valve = identify_valve(1e-3, [(u, y)])
    assert not isinstance(valve, str), valve
    assert valve.delay_cycles == delay
    assert valve.natural_frequency_rad_per_s.value == pytest.approx(omega, rel=0.01)
    assert valve.damping_ratio.value == pytest.approx(zeta, rel=0.02)
    assert valve.static_gain == pytest.approx(1.0, abs=0.01)


def test_a_still_spool_is_not_fitted() -> None:
    from service.commissioning.identify import identify_valve

    u = np.zeros(5000)
    assert "needs 0.001" in str(identify_valve(1e-3, [(u, u)]))


def test_the_valve_of_a_cia408_log_is_identified(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """A CiA 408 run of a valve slower and less damped than the datasheet (500 rad/s, 0.6):
    the written fdi and realism entries are its, and the pressure equations use them."""
    from ehfdi.demo import run_scenario_cia408

    plant = PlantOverrides(valve_natural_frequency_rad_per_s=500.0, valve_damping_ratio=0.6)
    log = tmp_path / "valve.mcap"
    run_scenario_cia408(dataclasses.replace(load_scenario("healthy"), plant=plant,
                                            duration_s=12.0), record=log)
    out = tmp_path / "id.yaml"
    assert ehfdi(["identify", str(log), "--out", str(out)]) == 0
    written = yaml.safe_load(out.read_text())
    assert written["fdi"]["regressors"]["valve_omega_rad_per_s"] == pytest.approx(500.0, rel=0.02)
    assert written["fdi"]["regressors"]["valve_damping"] == pytest.approx(0.6, rel=0.03)
    band = written["realism"]["valve_natural_frequency_rad_per_s"]
    assert band["min"] <= 500.0 <= band["max"]
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("valve:"))
    assert "delay 1 cycle(s)" in line and math.isfinite(float(line.split()[3]))
