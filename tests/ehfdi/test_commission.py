"""``ehfdi commission`` and the axis profile: a profile round-trips and refuses other
versions and unknown sections; a commissioning against the simulated CiA 408 valve writes
a profile that names its logs and that the service config loads with."""

from pathlib import Path

import pytest
import yaml

from dbc.config_io import ConfigError
from ehfdi.axis_profile import (
    AxisProfile,
    load_axis_profile,
    merged_config,
    save_axis_profile,
    service_config_with,
)
from ehfdi.cli.main import main as ehfdi
from service.config import load_service_config
from sim_node.params import PlantOverrides


def test_profile_round_trip_and_merge(tmp_path: Path) -> None:
    partial = {"model": {"mass_kg": {"nominal": 44.0, "min": 40.0, "max": 48.0}}}
    profile = AxisProfile().with_service(partial, ("a.mcap",)).with_commissioning(
        {"identification": {"log": "a.mcap"}})
    path = tmp_path / "axis.yaml"
    save_axis_profile(path, profile)
    back = load_axis_profile(path)
    assert back.logs == ("a.mcap",) and back.service == partial
    assert back.commissioning == {"identification": {"log": "a.mcap"}} and back.created_utc
    assert service_config_with(back).model.mass_kg.nominal == 44.0
    base = load_service_config()
    assert merged_config(base, back) == service_config_with(back)
    assert merged_config(base, AxisProfile()) == base
    # learning adds its logs once, in order
    again = back.with_service({}, ("a.mcap", "b.mcap"))
    assert again.logs == ("a.mcap", "b.mcap")


@pytest.mark.parametrize("text, key", [
    ("axis_profile: 2\nservice: {}\n", "axis_profile"),
    ("service: {}\n", "axis_profile"),
    ("axis_profile: 1\nservic: {}\n", "servic"),
    ("axis_profile: 1\nservice: [1]\n", "service"),
])
def test_profile_refused(tmp_path: Path, text: str, key: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_axis_profile(path)
    assert err.value.key == key


def test_profile_with_a_bad_entry_refused_by_the_config(tmp_path: Path) -> None:
    path = tmp_path / "axis.yaml"
    save_axis_profile(path, AxisProfile(service={"model": {"mass_kg": {"nominal": -1.0}}}))
    with pytest.raises(ConfigError):
        service_config_with(load_axis_profile(path))


def test_commission_cia408_writes_a_profile(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    out, logs = tmp_path / "axis.yaml", tmp_path / "logs"
    code = ehfdi(["commission", "--out", str(out), "--logs", str(logs), "--profile", "cia408",
                  "--learn-runs", "1", "--learn-s", "20"])
    assert code == 0, capsys.readouterr().err
    data = yaml.safe_load(out.read_text())
    assert data["axis_profile"] == 1
    assert data["logs"] == [str(logs / "commissioning.mcap"), str(logs / "learn1.mcap")]
    assert all(Path(p).is_file() for p in data["logs"])
    service = data["service"]
    # the valve's dynamics from the CiA 408 spool readings, the model from the run
    assert 500.0 < service["fdi"]["regressors"]["valve_omega_rad_per_s"] < 760.0
    assert {"mass_kg", "bulk_modulus_pa", "flow_gain_m3_per_s_sqrt_pa"} <= set(service["model"])
    assert service["fdi"]["normal_behaviour"]
    cfg = service_config_with(load_axis_profile(out))
    assert cfg.model.mass_kg.nominal == service["model"]["mass_kg"]["nominal"]
    printed = capsys.readouterr().out
    assert "axis profile written" in printed and "learning run 1/1" in printed


#: an axis off the datasheet: heavier, stiffer oil with entrained air, a stronger valve,
#: a leakier piston, and an underlapped spool (realism R5, R6)
OFF_DATASHEET = PlantOverrides(mass_kg=50.0, bulk_modulus_pa=2.4e8, flow_gain_factor=1.05,
                               internal_leakage_m3_per_s_pa=2e-13, air_fraction=0.004,
                               underlap_flow_gain_m3_per_s_sqrt_pa=8e-10,
                               underlap_width=0.025)
#: the tolerances of the profile's standstill figures against the truth. A blocked-port
#: sweep measures beta x k_q (dP/dt = beta / V x k_q x_v sqrt(dp)): beta(p) is checked as
#: beta x (the service's k_q) against the true beta x k_q, per pressure bin from 1 MPa to
#: 1 MPa below the supply (the rails' regularised flow law beyond), within 5 % (the sweep's
#: own error on drawn plants <= 3 %, docs/commissioning.md "Standstill tests"; the noise of
#: a bin of ~30 samples). The air fraction within 0.001; the underlap's width within 20 %
#: and each edge's conductance within 40 % (the staircase's equilibria are flow ratios:
#: the conductances are known relative to the flow gain and to each other, the leakages
#: enter their balance).
BETA_TOLERANCE, AIR_TOLERANCE, WIDTH_TOLERANCE, EDGE_TOLERANCE = 0.05, 1e-3, 0.2, 0.4
KQ_DATASHEET = 8.91e-8  # config/plant.yaml's flow gain


def test_commissioning_an_off_datasheet_axis_measures_its_null_and_bulk_modulus(
        tmp_path: Path) -> None:
    from ehfdi.commission import Commissioning, SimulatedAxis
    from sim_node.plant import effective_bulk_modulus

    lines: list[str] = []
    steps = Commissioning(SimulatedAxis(OFF_DATASHEET), load_service_config(), tmp_path,
                          say=lines.append)
    log = steps.commissioning_run()
    assert steps.identify(log) is None
    standstill = steps.profile.commissioning["standstill"]
    assert standstill["aborted"] is None
    bulk = standstill["bulk_modulus"]
    cfg = service_config_with(steps.profile)
    # the flow gain the service uses against the truth's (the datasheet's x 1.05)
    kq_ratio = cfg.model.flow_gain_m3_per_s_sqrt_pa.nominal / (KQ_DATASHEET * 1.05)
    checked = 0
    for p_pa, beta_pa in zip(bulk["pressure_pa"], bulk["bulk_modulus_pa"], strict=True):
        if 1e6 <= p_pa <= cfg.model.supply_pressure_pa - 1e6:
            truth = effective_bulk_modulus(p_pa, 2.4e8, 0.004)
            assert abs(beta_pa * kq_ratio / truth - 1.0) < BETA_TOLERANCE, (p_pa, beta_pa, truth)
            checked += 1
    assert checked >= 6  # the sweep covers most of the pressure range
    assert abs(bulk["air_fraction"] - 0.004) < AIR_TOLERANCE
    null = standstill["null_map"]
    assert abs(null["underlap_width"] / 0.025 - 1.0) < WIDTH_TOLERANCE
    for edge in ("pa", "at", "pb", "bt"):
        g = null[f"conductance_{edge}_m3_per_s_sqrt_pa"]
        assert abs(g / 8e-10 - 1.0) < EDGE_TOLERANCE, (edge, g)
    assert abs(null["hydraulic_null_command"]) < 2e-3  # the truth: the spool's centre
    assert len(standstill["decay"]) == 2
    assert any(line.startswith("standstill tests:") for line in lines)


def test_the_runs_that_learn_the_axis_are_not_paused_by_active_tests() -> None:
    """The shipped config runs a test on any detection; the commissioning run and the
    learning runs must follow their trajectories whatever the old sets alarm on."""
    from ehfdi.axis_profile import AxisProfile
    from ehfdi.commission import commissioning_config, learning_config

    base = load_service_config()
    assert base.fdi.active_tests == "on_detection"
    run, _ = commissioning_config(base)
    assert run.fdi.active_tests == "never" and not run.accommodation.enabled
    assert learning_config(base, AxisProfile(), None).fdi.active_tests == "never"
