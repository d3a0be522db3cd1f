"""``write_report`` on two short S1 logs (with and without accommodation), and the CLI."""

import argparse
import dataclasses
from pathlib import Path

import pytest

from ehfdi.cli import report as report_cli
from ehfdi.demo import run_scenario
from ehfdi.scenario import load_scenario
from service.config import load_service_config
from service.recording.report import write_report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FIGURES = ("residuals.png", "estimates.png", "tracking.png", "command.png")


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("logs")
    scenario = dataclasses.replace(load_scenario("S1"), duration_s=10.0)
    cfg = load_service_config()
    off = dataclasses.replace(cfg, accommodation=dataclasses.replace(cfg.accommodation, enabled=False))
    run_scenario(scenario, record=tmp / "a.mcap")
    run_scenario(scenario, record=tmp / "b.mcap", service=off)
    return tmp / "a.mcap", tmp / "b.mcap"


@pytest.mark.slow
def test_report_of_two_logs(logs: tuple[Path, Path], tmp_path: Path) -> None:
    out = tmp_path / "report"
    md_path = write_report(list(logs), out)
    assert md_path == out / "report.md"
    md = md_path.read_text()
    for name in FIGURES:
        png = out / name
        data = png.read_bytes()
        assert data[:8] == PNG_MAGIC, name
        assert 10_000 < len(data) < 2_000_000, (name, len(data))
        assert f"]({name})" in md, name
    assert "detection | 8.0" in md          # S1 bias at 8 s is detected at once
    assert md.count("P1_SENSOR_BIAS") == 2   # isolated in both logs
    assert "a.mcap" in md and "b.mcap" in md
    assert "accommodation start | disabled" in md
    assert "tracking RMS" in md


@pytest.mark.slow
def test_cli(logs: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "missing.mcap"
    args = argparse.Namespace(logs=[str(logs[0]), str(missing)], out=str(tmp_path))
    assert report_cli.run(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing.mcap" in err
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    assert report_cli.run(argparse.Namespace(logs=[str(junk)], out=None)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "junk.mcap" in err
    assert report_cli.run(argparse.Namespace(logs=[str(logs[0])], out=str(tmp_path / "r"))) == 0
    assert (tmp_path / "r" / "report.md").is_file()
