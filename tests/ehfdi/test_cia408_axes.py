"""Several CiA 408 valves in one service (the demo's run with the CiA 408 profile's
simulated valves, ehfdi/profiles/cia408.py; ServiceRuntime's shared ids): on one SYNC, a
fault on one valve leaves the other's run bit for bit what it is alone, each valve's run
is the one-valve run, each axis's log replays exactly; the axes' checks refuse what one
SYNC or one bus cannot carry."""

import dataclasses
from pathlib import Path

import pytest

from dbc.config_io import ConfigError
from ehfdi.axes import check_axes, load_axes, numbered_axes
from ehfdi.cli.main import main as ehfdi
from ehfdi.demo import run_axes as run_axes_cia408
from ehfdi.demo import run_scenario_cia408
from ehfdi.profiles import replay
from ehfdi.scenario import load_scenario
from service.config import ServiceConfig, at_cycle

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_two_valves_on_one_sync_run_as_each_runs_alone(cfg: ServiceConfig,
                                                       tmp_path: Path) -> None:
    faulty = dataclasses.replace(load_scenario("L1"), duration_s=10.0)
    healthy = dataclasses.replace(faulty, name="L1-healthy", faults=())
    cfgs = numbered_axes(at_cycle(cfg, 0.002), 2)
    both = run_axes_cia408([healthy, faulty], cfgs, record_dir=tmp_path)
    alone = [run_scenario_cia408(healthy, service=cfg, cycle_s=0.002, node_id=1),
             run_scenario_cia408(faulty, service=cfg, cycle_s=0.002, node_id=2)]
    for s, a in zip(both, alone, strict=True):
        assert s.tracking.tracking_rms_m == a.tracking.tracking_rms_m
        assert s.tracking.p1_range_pa == a.tracking.p1_range_pa
        assert s.faults == a.faults and s.fault_status_changes == a.fault_status_changes
        assert s.counts.service_samples == a.counts.service_samples == 5000
        assert s.counts.service_timeouts == 0 and s.counts.service_rejected_frames == 0
        assert s.counts.watchdog_trips == 0 and s.counts.lockstep_timeouts == 0
    assert both[0].faults == ()
    assert [f["isolated_as"] for f in both[1].faults] == ["INTERNAL_LEAKAGE"]
    for k in (1, 2):
        r = replay(tmp_path / f"axis{k}.mcap")
        assert r.match and r.outputs_differing == 0 and r.outputs_compared > 5000, k
        assert bool(r.logged_decisions) == (k == 2)


def test_one_sync_per_bus_and_the_budget(cfg: ServiceConfig, tmp_path: Path) -> None:
    at_1ms = numbered_axes(at_cycle(cfg, 0.001), 2)
    with pytest.raises(ConfigError, match=r"does not fit.*device\.cycle_s"):
        check_axes(at_1ms, "test")
    at_2ms = numbered_axes(at_cycle(cfg, 0.002), 3)
    assert check_axes(at_2ms, "test")[0].worst_load < 0.8
    mixed = [at_2ms[0], at_cycle(at_2ms[1], 0.005)]
    with pytest.raises(ConfigError, match="one SYNC"):
        check_axes(mixed, "test")
    with pytest.raises(ConfigError, match="mixes the dbc and cia408"):
        check_axes([numbered_axes(cfg, 1)[0], at_2ms[1]], "test")
    # several valves: each axis's status frames follow its node id, so 1..15 only
    far = dataclasses.replace(at_2ms[1], device=dataclasses.replace(at_2ms[1].device,
                                                                   node_id=20))
    with pytest.raises(ConfigError, match=r"outside 1\.\.15"):
        check_axes([at_2ms[0], far], "test")
    assert check_axes([far], "test")  # one valve: any node id
    # the shipped file: refused at 1 ms, fits at 2 ms
    shipped = REPO / "config" / "axes_cia408.yaml"
    with pytest.raises(ConfigError, match="does not fit"):
        load_axes(shipped)
    cfgs, budgets = load_axes(shipped, cycle_s=0.002)
    assert [c.device.node_id for c in cfgs] == [1, 2] and budgets[0].fits
    assert all(c.runtime.period_s == c.device.cycle_s == 0.002 for c in cfgs)


@pytest.mark.slow
def test_the_demo_runs_several_valves_and_refuses_them_at_1_ms(
        capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture,
        tmp_path: Path) -> None:
    assert ehfdi(["demo", "--axes", "2", "--profile", "cia408", "--duration", "0.5",
                  "--no-record"]) == 2
    assert "does not fit" in capsys.readouterr().err
    out = tmp_path / "run"
    assert ehfdi(["demo", "--axes", "2", "--profile", "cia408", "--cycle-ms", "2",
                  "--scenario", "L1", "--duration", "9", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "axis 1 (node id 1):" in text and "axis 2 (node id 2):" in text
    assert (out / "axis1.mcap").exists() and (out / "axis2.mcap").exists()
    # every log line of the service names the axis it is about (ServiceRuntime's filter)
    status = [m for m in caplog.messages if "fault status:" in m]
    assert status and all(m.startswith("axis 2: fault status: ") for m in status), status
