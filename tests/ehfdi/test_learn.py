"""``ehfdi learn``: the normal behaviour learnt from a healthy MCAP log of an axis goes into
its axis profile, which ``service_config_with`` loads (and with which the learnt variant
loads); unusable input is refused with one line, exit 2."""

import dataclasses
from pathlib import Path

import pytest
import yaml

from ehfdi.axis_profile import AxisProfile, load_axis_profile, save_axis_profile, service_config_with
from ehfdi.cli.main import main as ehfdi
from ehfdi.demo import run_scenario
from ehfdi.scenario import load_scenario
from service.normal_config import TABLE_VERSION
from service.trajectory import TrajectoryConfig
from sim_node.params import PlantOverrides

#: an axis off the reference: heavier, softer oil, more flow gain, a healthy leakage
TRUTH = PlantOverrides(mass_kg=50.0, bulk_modulus_pa=2.4e8, flow_gain_factor=1.05,
                       internal_leakage_m3_per_s_pa=2e-13)


@pytest.fixture(scope="module")
def healthy_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("learn")
    sc = dataclasses.replace(load_scenario("healthy"), plant=TRUTH, seed=4, duration_s=40.0,
                             trajectory=TrajectoryConfig(kind="sine", amplitude_m=0.05,
                                                         frequency_hz=0.5, taper_s=1.0))
    run_scenario(sc, record=d / "healthy.mcap")
    return d / "healthy.mcap"


def test_learn_writes_a_profile_the_service_config_loads(
        healthy_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    profile = tmp_path / "axis.yaml"
    save_axis_profile(profile, AxisProfile(service={"fdi": {"bls": {"k_sigma": 3.0}}}))
    out = tmp_path / "learnt.yaml"
    capsys.readouterr()
    assert ehfdi(["learn", str(healthy_log), "--axis-profile", str(profile),
                  "--out", str(out)]) == 0
    text = capsys.readouterr().out
    for name in ("p1: coverage", "p2: coverage", "velocity: coverage", "blocks per region"):
        assert name in text
    learnt = load_axis_profile(out)
    assert learnt.logs == (str(healthy_log),)
    assert learnt.service["fdi"]["bls"] == {"k_sigma": 3.0}  # the rest of the profile kept
    cfg = service_config_with(learnt)
    table = cfg.fdi.normal_behaviour
    assert table is not None and table["version"] == TABLE_VERSION and cfg.fdi.bls.k_sigma == 3.0
    assert set(table["residuals"]) == {"p1", "p2", "velocity"}
    # the learnt variant loads with it, and a profile saying so is a valid one
    with_variant = learnt.with_service({"fdi": {"variant": "learnt"}})
    save_axis_profile(tmp_path / "v.yaml", with_variant)
    assert service_config_with(load_axis_profile(tmp_path / "v.yaml")).fdi.variant == "learnt"
    # learnt again over the written profile: the table is replaced, not merged
    assert ehfdi(["learn", str(healthy_log), "--axis-profile", str(out)]) == 0
    again = yaml.safe_load(out.read_text())["service"]["fdi"]["normal_behaviour"]
    assert again["residuals"]["p1"]["regions"].keys() == table["residuals"]["p1"]["regions"].keys()


def test_the_learnt_variant_without_a_table_fails_at_config_load(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]
                                                                 ) -> None:
    profile = tmp_path / "axis.yaml"
    save_axis_profile(profile, AxisProfile(service={"fdi": {"variant": "learnt"}}))
    from dbc.config_io import ConfigError

    with pytest.raises(ConfigError, match="variant learnt needs a learnt table"):
        service_config_with(load_axis_profile(profile))


@pytest.mark.parametrize("case", ["missing", "short"])
def test_unusable_input_is_refused_in_one_line(healthy_log: Path, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str],
                                               case: str) -> None:
    profile = tmp_path / "axis.yaml"
    save_axis_profile(profile, AxisProfile())
    log = tmp_path / "none.mcap"
    if case == "short":
        sc = dataclasses.replace(load_scenario("healthy"), plant=TRUTH, duration_s=3.0)
        run_scenario(sc, record=log)
    capsys.readouterr()
    assert ehfdi(["learn", str(log), "--axis-profile", str(profile)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ehfdi learn: ")
    assert ("no such file" in err[0]) if case == "missing" else ("longer logs" in err[0])
