"""The fdi settings in sections (service/config.py, FdiConfig): a section's key given flat
under ``fdi:`` loads into its section with one warning line naming both keys; given in both
places, or unknown in a section, it is a one-line error naming it; the sections round-trip
through the log's config attachment."""

import dataclasses
import logging
import typing
from pathlib import Path
from typing import Any

import pytest
import yaml
from support import REPO

from dbc.config_io import ConfigError, from_mapping, section_of_keys, to_mapping
from ehfdi.axes import load_axes
from service.config import FdiConfig, ServiceConfig, load_service_config
from service.recording.reader import read_log
from service.recording.replay import log_config
from service.recording.session import CONFIG_ATTACHMENT, config_yaml

SERVICE_YAML = REPO / "config" / "service.yaml"
OLD_LOG = REPO / "tests" / "data" / "replay_l2_before_redesign.mcap"


def _sections() -> dict[str, type]:
    hints = typing.get_type_hints(FdiConfig)
    return {f.name: hints[f.name] for f in dataclasses.fields(FdiConfig)
            if dataclasses.is_dataclass(hints[f.name])}


def _flat(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` (a service config mapping) with every fdi section's keys directly under fdi."""
    fdi: dict[str, Any] = {}
    for key, value in data["fdi"].items():
        if key in _sections():
            fdi.update(value)
        else:
            fdi[key] = value
    return {**data, "fdi": fdi}


def _write(path: Path, data: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_every_section_has_fewer_than_20_fields() -> None:
    sections = _sections()
    assert len(dataclasses.fields(FdiConfig)) < 20
    assert set(sections) >= {"regressors", "bls", "residuals", "jump", "stuck", "drift",
                             "observers", "decision"}
    for name, tp in sections.items():
        assert 0 < len(dataclasses.fields(tp)) < 20, name


def test_the_table_of_flat_keys_is_the_sections_fields() -> None:
    table = section_of_keys(FdiConfig)
    expected = {f.name: name for name, tp in _sections().items() for f in dataclasses.fields(tp)}
    assert table == expected and table["k_sigma"] == "bls"
    assert table["late_quiet_s"] == "decision" and table["valve_damping"] == "regressors"
    assert section_of_keys(ServiceConfig) == {}  # only where declared


def test_a_flat_config_loads_like_the_sectioned_one_with_a_warning_per_key(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    sectioned = yaml.safe_load(SERVICE_YAML.read_text())
    flat = _write(tmp_path / "flat.yaml", _flat(sectioned))
    with caplog.at_level(logging.WARNING, logger="dbc.config_io"):
        old = load_service_config(flat)
    assert old == load_service_config(SERVICE_YAML)
    lines = [r.getMessage() for r in caplog.records]
    moved = sum(len(v) for k, v in sectioned["fdi"].items() if k in _sections())
    assert moved > 30 and len(lines) == moved  # one line per key
    assert f"{flat}: fdi.k_sigma is now fdi.bls.k_sigma" in lines
    assert f"{flat}: fdi.late_quiet_s is now fdi.decision.late_quiet_s" in lines
    assert all("\n" not in line for line in lines)


def test_a_key_given_flat_and_in_its_section_is_an_error_naming_both(tmp_path: Path) -> None:
    data = yaml.safe_load(SERVICE_YAML.read_text())
    data["fdi"]["k_sigma"] = 5.0
    f = _write(tmp_path / "both.yaml", data)
    with pytest.raises(ConfigError) as info:
        load_service_config(f)
    msg = str(info.value)
    assert str(f) in msg and "fdi.k_sigma" in msg and "fdi.bls.k_sigma" in msg
    assert "\n" not in msg


def test_an_unknown_key_in_a_section_is_an_error_naming_it(tmp_path: Path) -> None:
    data = yaml.safe_load(SERVICE_YAML.read_text())
    data["fdi"]["bls"]["late_quiet_s"] = 0.2  # a key of another section
    f = _write(tmp_path / "unknown.yaml", data)
    with pytest.raises(ConfigError) as info:
        load_service_config(f)
    msg = str(info.value)
    assert "fdi.bls.late_quiet_s: unknown key" in msg and "\n" not in msg
    data["fdi"]["bls"] = {"k_sigma": 4.0, "bogus_s": 1.0}
    with pytest.raises(ConfigError, match=r"fdi\.bls\.bogus_s: unknown key"):
        load_service_config(_write(f, data))


def test_a_section_checks_its_own_ranges_and_rules() -> None:
    with pytest.raises(ConfigError, match=r"s\.yaml: fdi\.jump\.jump_other_ratio: must be <= 1"):
        from_mapping(FdiConfig, {"jump": {"jump_other_ratio": 2.0}}, source="s.yaml", path="fdi")
    with pytest.raises(ConfigError, match=r"fdi\.jump\.jump_other_ratio: must be <= 1"):
        from_mapping(FdiConfig, {"jump_other_ratio": 2.0}, source="s.yaml", path="fdi")
    with pytest.raises(ConfigError, match=r"fdi\.bls: force_window_s .* whole multiple of hop_s"):
        from_mapping(FdiConfig, {"hop_s": 0.3}, source="s.yaml", path="fdi")
    with pytest.raises(ConfigError, match=r"fdi\.bls: must be a mapping"):
        from_mapping(FdiConfig, {"bls": 3, "k_sigma": 4.0}, source="s.yaml", path="fdi")


def test_the_sections_round_trip_through_the_log_attachment() -> None:
    cfg = load_service_config()
    text = config_yaml(cfg)
    assert yaml.safe_load(text)["fdi"]["bls"]["k_sigma"] == cfg.fdi.bls.k_sigma
    assert from_mapping(ServiceConfig, yaml.safe_load(text), source=CONFIG_ATTACHMENT) == cfg
    assert from_mapping(ServiceConfig, to_mapping(cfg), source="mapping") == cfg


def test_an_earlier_log_s_flat_config_takes_a_sectioned_override(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    log = read_log(OLD_LOG, topics=set())
    assert "k_sigma" in yaml.safe_load(log.attachments[CONFIG_ATTACHMENT])["fdi"]  # flat
    with caplog.at_level(logging.WARNING, logger="dbc.config_io"):
        plain = log_config(log)
    assert plain.fdi.bls.k_sigma == 4.0 and plain.fdi.decision.restart_quiet_s == 2.0
    assert any("fdi.k_sigma is now fdi.bls.k_sigma" in r.getMessage() for r in caplog.records)
    override = tmp_path / "override.yaml"
    override.write_text("fdi:\n  bls:\n    k_sigma: 5.0\n")
    tuned = log_config(log, override)
    assert tuned.fdi.bls.k_sigma == 5.0
    assert dataclasses.replace(tuned.fdi, bls=plain.fdi.bls) == plain.fdi


def test_an_axis_may_override_a_section_key_flat(tmp_path: Path) -> None:
    axes = tmp_path / "axes.yaml"
    axes.write_text(f"base: {SERVICE_YAML}\naxes:\n  - node_id: 1\n"
                    "  - node_id: 2\n    fdi: {k_sigma: 5.0}\n")
    cfgs, _ = load_axes(axes)
    assert cfgs[0].fdi.bls.k_sigma == 4.0 and cfgs[1].fdi.bls.k_sigma == 5.0
    assert cfgs[1].fdi.bls.window_s == cfgs[0].fdi.bls.window_s
