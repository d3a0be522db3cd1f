"""The randomized campaign (docs/campaign.md): a small seeded campaign through the CLI
writes its JSON and Markdown, a healthy draw raises nothing, and the corners where the gains
before the margin design limit-cycled or raised false alarms (a slow spool with a lagging
pressure sensor; the lowest supply with the largest droop) track without either."""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from support import REPO

from ehfdi.campaign.draw import draw_run
from ehfdi.campaign.run import judge, run_one, simulate
from ehfdi.cli.main import main as ehfdi
from service.config import ServiceConfig


@pytest.mark.slow
def test_a_small_seeded_campaign_writes_json_and_markdown(tmp_path: Path, capsys) -> None:
    out, md = tmp_path / "c.json", tmp_path / "c.md"
    # seeds 4-6: an internal leakage, a healthy run, a valve gain loss with bus trouble
    assert ehfdi(["campaign", "--runs", "3", "--seed", "4", "--jobs", "2", "--json", str(out),
                  "--markdown", str(md)]) == 0
    doc = json.loads(out.read_text())
    assert doc["seeds"] == [4, 6] and doc["supply_sensor"] and not doc["interrupted"]
    runs = {r["seed"]: r for r in doc["runs"]}
    assert set(runs) == {4, 5, 6} and runs[6]["bus_trouble"]
    assert [f["fault_class"] for f in runs[4]["faults"]] == ["internal_leakage"]
    assert runs[5]["faults"] == [] and runs[5]["false_alarms"] == 0
    s = doc["summary"]
    assert s["runs"] == 3 and s["healthy_runs"] == 1 and set(s["classes"]) >= {"air", "p1_stuck"}
    for key in ("false_alarms_per_hour", "limit_cycles", "harm", "safe_stops",
                "second_fault_detection_rate"):
        assert key in s
    text = md.read_text()
    assert "| figure | goal | measured | met |" in text and "| internal_leakage |" in text
    assert "3 runs in" in capsys.readouterr().out


@pytest.mark.slow
def test_a_healthy_draw_raises_nothing() -> None:
    """Seed 24: a healthy axis drawn from every set (realism included), sine 52 mm 0.74 Hz.
    Measured: tracking 0.183 mm RMS, 0.066 of the command above 10 Hz."""
    o = run_one(24)
    assert o.faults == () and o.events == () and o.false_alarms == 0
    assert not o.limit_cycle and not o.safe_stop and o.rms_m < 3e-4


def _corner(cfg: ServiceConfig, seed: int, supply_sensor: bool = True, **plant: float):
    run = draw_run(seed, cfg)
    sc = dataclasses.replace(run.scenario, plant=dataclasses.replace(run.scenario.plant, **plant),
                             supply_sensor=supply_sensor)
    run = dataclasses.replace(run, scenario=sc)
    return judge(run, cfg, simulate(run, cfg))


# Measured: 0.049 / 0.066 of the command above 10 Hz at the slow-spool corner (the
# limit-cycle criterion is 0.3), tracking 0.117 / 0.171 mm (seeds 5 / 24); the gains before
# the earlier gains limit-cycled there at 0.67-0.9. Supply corner: 0.069, 0.183 mm, both modes.
@pytest.mark.slow
@pytest.mark.parametrize("seed", [5, 24])
def test_slow_spool_with_sensor_lag_tracks_without_limit_cycle_or_alarm(cfg: ServiceConfig,
                                                                        seed: int) -> None:
    r = cfg.realism
    o = _corner(cfg, seed, valve_natural_frequency_rad_per_s=r.valve_natural_frequency_rad_per_s.min,
                valve_damping_ratio=r.valve_damping_ratio.min,
                pressure_sensor_lag_s=r.pressure_sensor_lag_s.max)
    assert not o.limit_cycle and o.max_oscillation_rms < 0.5 * 0.3, o.max_oscillation_rms
    assert o.events == () and o.rms_m < 5e-4


@pytest.mark.slow
@pytest.mark.parametrize("supply_sensor", [True, False])
def test_lowest_supply_with_largest_droop_raises_no_alarm(cfg: ServiceConfig,
                                                          supply_sensor: bool) -> None:
    r = cfg.realism
    rated_flow = cfg.model.flow_gain_m3_per_s_sqrt_pa.nominal * cfg.model.rated_pressure_drop_pa ** 0.5
    o = _corner(cfg, 24, supply_sensor, supply_pressure_pa=r.supply_pressure_pa.min,
                supply_droop_pa_per_m3_per_s=r.supply_droop_at_rated_flow_pa.max / rated_flow)
    assert not o.limit_cycle and o.events == () and o.rms_m < 5e-4


def _campaign_in_a_subprocess(*options: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    return subprocess.run([sys.executable, "-m", "ehfdi.cli.main", "campaign", "--jobs", "1",
                           *options], capture_output=True, text=True, env=env, cwd=REPO,
                          timeout=120)


@pytest.mark.slow
def test_a_campaign_says_where_it_runs_and_shows_dasks_logs_only_with_verbose() -> None:
    """Default: one line naming the cluster (and its dashboard, if any), the progress as
    plain lines (stderr is no terminal here), none of Dask's INFO life-cycle lines from the
    scheduler, the nanny or the worker process. With -v those are shown."""
    quiet = _campaign_in_a_subprocess("--runs", "2")
    assert quiet.returncode == 0, quiet.stderr
    lines = quiet.stderr.splitlines()
    assert [line for line in lines if line.startswith("dask: ")] == [lines[0]], lines
    assert lines[0].startswith("dask: 1 worker on a local cluster; ")
    assert not [line for line in lines if "INFO" in line or "distributed." in line], lines
    assert "\r" not in quiet.stderr and lines[-1].startswith("[2/2] seed "), lines
    assert "2 runs in" in quiet.stdout

    verbose = _campaign_in_a_subprocess("--runs", "1", "-v")
    assert verbose.returncode == 0, verbose.stderr
    assert "INFO distributed.scheduler" in verbose.stderr  # this process's scheduler
    assert "distributed.worker - INFO" in verbose.stderr  # the worker process's own handler
