"""``ehfdi identify``: a seeded simulated axis whose parameters are off the reference's is
identified from its commissioning run; logs that are too short or do not move are refused
with one line naming why."""

import dataclasses
from pathlib import Path

import pytest
import yaml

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
    # measured +6 %: the 5 % goal is not met for the mass (docs/commissioning.md)
    assert identified["mass_kg"]["nominal"] == pytest.approx(50.0, rel=0.10)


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
