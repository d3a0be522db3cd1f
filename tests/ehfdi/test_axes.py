"""Several axes in one service (ehfdi/axes.py, ehfdi.demo.run_axes): a fault on one axis
leaves every other axis's run bit for bit what it is alone; the axes file and the bus
budget refuse what does not fit."""

import dataclasses
from pathlib import Path

import pytest

from dbc.config_io import ConfigError
from ehfdi.axes import check_axes, load_axes, numbered_axes
from ehfdi.bus_budget import MAX_BUS_LOAD, axes_budget
from ehfdi.cli.main import main as ehfdi
from ehfdi.demo import run_axes, run_scenario
from ehfdi.scenario import load_scenario
from service.config import ServiceConfig


@pytest.mark.slow
def test_a_fault_on_one_axis_leaves_the_others_as_they_are_alone(cfg: ServiceConfig) -> None:
    healthy = dataclasses.replace(load_scenario("healthy"), duration_s=5.0)
    faulty = dataclasses.replace(healthy, name="s1_early", faults=tuple(
        dataclasses.replace(f, onset_s=3.0) for f in load_scenario("S1").faults))
    axes = run_axes([healthy, healthy, faulty], numbered_axes(cfg, 3))
    alone = run_scenario(healthy)
    for s in axes[:2]:
        assert s.faults == () and s.fault_status_changes == alone.fault_status_changes == ()
        assert s.tracking.tracking_rms_m == alone.tracking.tracking_rms_m
        assert s.tracking.p1_range_pa == alone.tracking.p1_range_pa and s.counts.rejected_frames == 0
        assert s.counts.service_rejected_frames == 0
        assert s.counts.service_samples == alone.counts.service_samples
    detected = axes[2].faults
    assert [f["isolated_as"] for f in detected] == ["P1_SENSOR_BIAS"]


def test_the_budget_adds_axes_per_bus_and_refuses_an_overfull_one(cfg: ServiceConfig) -> None:
    one = axes_budget(numbered_axes(cfg, 1))[0]
    three = axes_budget(numbered_axes(cfg, 3))[0]
    assert 0.25 < one.worst_load < 0.27 and three.worst_load == pytest.approx(3 * one.worst_load)
    assert three.fits and 4 * one.worst_load > MAX_BUS_LOAD
    with pytest.raises(ConfigError, match="does not fit"):
        check_axes(numbered_axes(cfg, 4), "test")
    # the fourth axis on a bus of its own, or all four at a 2 ms period, fit
    four = numbered_axes(cfg, 4)
    four[3] = dataclasses.replace(four[3], bus=dataclasses.replace(cfg.bus, channel="can1"))
    assert [b.node_ids for b in check_axes(four, "test")] == [(1, 2, 3), (4,)]
    slow = [dataclasses.replace(c, runtime=dataclasses.replace(c.runtime, period_s=0.002))
            for c in numbered_axes(cfg, 4)]
    assert check_axes(slow, "test")[0].worst_load < MAX_BUS_LOAD


def test_the_axes_file_merges_each_axis_onto_the_base(tmp_path: Path) -> None:
    cfgs, budgets = load_axes(Path(__file__).parents[2] / "config" / "axes.yaml")
    assert [c.device.node_id for c in cfgs] == [1, 2]
    assert cfgs[1].trajectory.amplitude_m == 0.03 and cfgs[0].trajectory != cfgs[1].trajectory
    assert cfgs[0].model == cfgs[1].model and budgets[0].node_ids == (1, 2)
    bad = tmp_path / "bad.yaml"
    for text, reason in [("axes: []\n", "no axis"),
                         ("axes: [{node_id: 1}, {node_id: 1}]\n", "twice"),
                         ("axes: [{node_id: 17}]\n", "outside 1..15"),
                         ("axes: [{trajectory: {}}]\n", "node_id"),
                         ("axis: []\n", "axes")]:
        bad.write_text(text)
        with pytest.raises(ConfigError, match=reason):
            load_axes(bad)


def test_the_demo_refuses_axes_that_do_not_fit(capsys: pytest.CaptureFixture[str]) -> None:
    assert ehfdi(["demo", "--axes", "4", "--duration", "1", "--no-record"]) == 2
    assert "does not fit" in capsys.readouterr().err
    assert ehfdi(["demo", "--axes", "2", "--fault-axis", "3", "--no-record"]) == 2
