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
                  "--learn-runs", "1", "--learn-s", "6"])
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
