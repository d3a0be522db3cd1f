"""Config errors: one clear line naming file and key, exit code 2, never a traceback."""

import subprocess
import sys
from pathlib import Path

import pytest
from support import REPO

from dbc.config_io import ConfigError, load_file
from ehfdi.cli.main import main as ehfdi
from ehfdi.scenario import available_scenarios, load_scenario
from sim_node.config import SimNodeConfig, load_sim_node_config
from sim_node.params import load_plant


def test_shipped_configs_load() -> None:
    load_plant()
    load_sim_node_config()
    names = available_scenarios()
    for fid in ("healthy", "L1", "L2", "L1r", "C1", "C1r", "C2", "E1", "S1", "S2", "S3", "S4", "V1"):
        assert fid in names
    for name in names:
        assert load_scenario(name).schedule() is not None


@pytest.mark.parametrize(
    ("text", "key", "words"),
    [
        ("bogus: 1\n", "bogus", "unknown key"),
        ("node: {watchdog_s: -1}\n", "node.watchdog_s", "must be > 0"),
        ("node: {watchdog_s: fast}\n", "node.watchdog_s", "must be a number"),
        ("node: {injection_enabled: 1}\n", "node.injection_enabled", "true or false"),
        ("timing: {mode: slow}\n", "timing.mode", "must be one of"),
        ("bus: {interface: nosuch}\n", "bus", "not a python-can interface"),
        ("seed: [1, 2\n", "line", "invalid YAML"),
    ],
)
def test_bad_values_name_file_and_key(tmp_path: Path, text: str, key: str, words: str) -> None:
    f = tmp_path / "node.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_file(SimNodeConfig, f)
    msg = str(info.value)
    assert str(f) in msg and key in msg and words in msg
    assert "\n" not in msg


def _shipped_with(tmp_path: Path, name: str, old: str, new: str) -> Path:
    """A copy of the shipped ``config/NAME`` with ``old`` replaced by ``new``."""
    text = (REPO / "config" / name).read_text()
    assert old in text
    f = tmp_path / name
    f.write_text(text.replace(old, new))
    return f


def test_plant_cross_checks(tmp_path: Path) -> None:
    f = _shipped_with(tmp_path, "plant.yaml", "relief_pressure_pa: 8.0e6", "relief_pressure_pa: 5.0e6")
    with pytest.raises(ConfigError, match=r"hydraulics: relief_pressure_pa must be at least"):
        load_plant(f)


def test_batch_ls_windows_must_be_whole_hops(tmp_path: Path) -> None:
    from service.config import load_service_config

    f = _shipped_with(tmp_path, "service.yaml", "window_s: 0.3 ", "window_s: 0.33")
    with pytest.raises(ConfigError, match=r"fdi.bls: window_s \(0.33 s\) must be a whole multiple of hop_s"):
        load_service_config(f)


def test_arsr_gain_times_period_must_be_below_one(tmp_path: Path) -> None:
    """The reconstructions and their bounds are forward-Euler steps: k T >= 1 would make
    them unstable and the bound no bound (service/fdi/arsr.py)."""
    from service.config import load_service_config

    f = _shipped_with(tmp_path, "service.yaml", "arsr_gain_per_s: 200.0", "arsr_gain_per_s: 1000.0")
    with pytest.raises(ConfigError,
                       match=r"fdi.residuals.arsr_gain_per_s x runtime.period_s = 1 must be below 1"):
        load_service_config(f)


def test_a_cia408_axis_samples_once_per_sync(tmp_path: Path) -> None:
    """CiA 408: the sample period is the SYNC cycle (docs/cia408.md, "Cycle times"); a
    config with the two unequal is refused, ``at_cycle`` derives a consistent one."""
    from service.config import ARSR_MAX_GAIN_TIMES_PERIOD, at_cycle, load_service_config

    f = _shipped_with(tmp_path, "service.yaml", "profile: dbc", "profile: cia408")
    f.write_text(f.read_text().replace("cycle_s: 0.001", "cycle_s: 0.005"))
    with pytest.raises(ConfigError, match=r"device.cycle_s 0.005 s differs from runtime.period_s"):
        load_service_config(f)
    base = load_service_config()
    five = at_cycle(base, 0.005)
    assert five.device.profile == "cia408" and five.runtime.period_s == five.device.cycle_s == 0.005
    assert five.runtime.sensor_timeout_s == pytest.approx(5 * base.runtime.sensor_timeout_s)
    assert five.fdi.residuals.arsr_gain_per_s * 0.005 == pytest.approx(ARSR_MAX_GAIN_TIMES_PERIOD)
    assert five.fdi.residuals.velocity_arsr_gain_per_s * 0.005 == pytest.approx(ARSR_MAX_GAIN_TIMES_PERIOD)
    assert (at_cycle(base, 0.004).fdi.residuals.velocity_arsr_gain_per_s
            == base.fdi.residuals.velocity_arsr_gain_per_s)
    assert at_cycle(base, 0.001).fdi == base.fdi
    assert ehfdi(["service", "--cycle-ms", "5", "--duration", "0.01"]) == 2  # DBC profile


def test_missing_key_and_missing_file(tmp_path: Path) -> None:
    f = tmp_path / "plant.yaml"
    f.write_text("mechanics: {mass_kg: 40}\n")
    with pytest.raises(ConfigError, match=r"mechanics\.viscous_damping_n_s_per_m: missing required key"):
        load_plant(f)
    with pytest.raises(ConfigError, match="file not found"):
        load_plant(tmp_path / "nope.yaml")


def test_scientific_notation_without_sign_is_a_float(tmp_path: Path) -> None:
    assert load_plant().mechanics.end_stop_stiffness_n_per_m == 2.0e7


def test_cli_exit_code_2_and_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "s.yaml"
    bad.write_text("name: x\nfaults: [{id: L9}]\n")
    assert ehfdi(["demo", "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "faults[0].id" in err and "unknown fault id 'L9'" in err
    assert ehfdi(["demo", "--scenario", "no-such-scenario"]) == 2
    assert "no such scenario" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_bad_config_in_a_subprocess_prints_no_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "node.yaml"
    bad.write_text("node: {watchdog_s: 0}\n")
    proc = subprocess.run(
        [sys.executable, "-m", "ehfdi.cli.main", "sim-node", "--config", str(bad)],
        capture_output=True, text=True, timeout=60, cwd=REPO,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "node.watchdog_s: must be > 0" in proc.stderr


def test_every_subcommand_has_help(capsys: pytest.CaptureFixture[str]) -> None:
    for cmd in ("demo", "sim-node", "inject"):
        with pytest.raises(SystemExit) as info:
            ehfdi([cmd, "--help"])
        assert info.value.code == 0
        out = capsys.readouterr().out
        assert "usage: ehfdi " + cmd in out
    with pytest.raises(SystemExit):
        ehfdi(["sim-node", "--help"])
    assert "--interface" in capsys.readouterr().out


def test_the_top_level_help_lists_every_command_and_inject_loads_no_simulator(
        capsys: pytest.CaptureFixture[str]) -> None:
    from ehfdi.cli.main import COMMANDS

    with pytest.raises(SystemExit):
        ehfdi(["--help"])
    out = capsys.readouterr().out
    assert all(name in out for name in COMMANDS)
    # only the named command's module is imported: `ehfdi inject` starts in a fraction of
    # a second and compiles no kernels (minutes inside the CI's emulated VM)
    code = ("import sys; from ehfdi.cli.main import build_parser; "
            "build_parser(['-v', 'inject', 'L1']).parse_args(['-v', 'inject', 'L1']); "
            "from ehfdi.cli import inject; from sim_node.config import load_sim_node_config; "
            "load_sim_node_config(); "
            "print(sorted(m for m in ('numba', 'service.pipeline', 'sim_node.simulator') "
            "if m in sys.modules))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, check=True)
    assert res.stdout.strip() == "[]", res.stdout + res.stderr
