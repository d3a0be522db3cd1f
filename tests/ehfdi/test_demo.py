"""`ehfdi demo`: the main job end to end on the virtual bus."""

import json
from dataclasses import replace
from pathlib import Path

import pytest

from ehfdi.cli.main import main as ehfdi
from ehfdi.demo import run_scenario
from ehfdi.scenario import load_scenario


@pytest.mark.slow
def test_demo_json_summary(tmp_path: Path, capsys) -> None:
    out = tmp_path / "demo.json"
    assert ehfdi(["demo", "--scenario", "L1", "--duration", "10", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "tracking RMS 2 s..fault [mm]" in text and "P1 range [MPa]" in text
    data = json.loads(out.read_text())
    assert data["scenario"] == "L1" and data["mode"] == "lockstep"
    assert data["controller"] == "arc"
    assert data["fault_onset_s"] == 8.0
    # bounds: the measured value (this seed, this code) x 1.5. Before the fault 0.0412 mm
    # RMS; 2.02 mm max |e| 2..10 s and 0.310 mm RMS over 2..10 s, measured against the
    # reference the service follows: the shipped policy compensates the leakage only once
    # the null hold has confirmed it (1.7 s after the onset), and the loop holds the axis
    # at rest for the test with the leakage uncompensated (the seed's policy, compensating
    # on the isolation: 0.996 mm max, 0.114 mm RMS)
    assert 0 < data["tracking_rms_before_fault_m"] < 0.062e-3
    assert data["tracking_rms_after_fault_m"] > data["tracking_rms_before_fault_m"]
    assert data["tracking_rms_before_fault_m"] <= data["tracking_max_m"] < 3.0e-3
    assert 0 < data["tracking_rms_m"] <= data["tracking_max_m"]
    assert data["tracking_rms_m"] < 0.47e-3
    assert data["lockstep_timeouts"] == 0 and data["watchdog_trips"] == 0
    assert data["rejected_frames"] == 0 and data["service_rejected_frames"] == 0
    assert data["service_samples"] == 10000 and data["service_timeouts"] == 0
    assert data["nan_commands"] == 0
    # P1 swings with the sine (1.0 .. 3.5 MPa measured), well away from 0 and from supply
    assert 0.5e6 < data["p1_range_pa"][0] < 1.5e6 and 3.0e6 < data["p1_range_pa"][1] < 5.0e6


@pytest.mark.slow
def test_demo_pid_baseline_is_worse_than_arc() -> None:
    sc = replace(load_scenario("healthy"), duration_s=4.0)
    arc = run_scenario(sc, controller="arc")
    pid = run_scenario(sc, controller="pid")
    assert arc.controller == "arc" and pid.controller == "pid"
    # measured over these 4 s: PID 0.0863 mm, ARC / PID 0.463; bounds x 1.5
    assert pid.tracking.tracking_rms_m < 0.13e-3
    assert arc.tracking.tracking_rms_m < 0.7 * pid.tracking.tracking_rms_m


@pytest.mark.slow
def test_demo_is_deterministic_in_lockstep() -> None:
    sc = replace(load_scenario("healthy"), duration_s=3.0)
    a, b = run_scenario(sc), run_scenario(sc)
    assert a.tracking.tracking_rms_m == b.tracking.tracking_rms_m
    assert a.tracking.p1_range_pa == b.tracking.p1_range_pa


@pytest.mark.slow
def test_demo_realtime_mode_runs() -> None:
    sc = replace(load_scenario("healthy"), duration_s=2.5)
    s = run_scenario(sc, realtime=True)
    assert s.mode == "realtime"
    assert s.counts.realtime_factor <= 1.05
    # loose bound: a loaded machine misses deadlines (the service's safe state holds the
    # spool for a few ms each time: 3.4 mm with 6 of them in 2.5 s, measured while a VM
    # ran on the other core); an open loop is ~35 mm off
    assert s.tracking.tracking_rms_m < 10e-3 and s.counts.service_samples == 2500


@pytest.mark.slow
def test_demo_json_lists_every_fault_status_change(tmp_path: Path, capsys) -> None:
    """A fault detected, isolated and cleared again is in the summary: one episode with its
    times, and every change of the fault status in order (the status at the end is healthy,
    which alone said nothing)."""
    out = tmp_path / "demo.json"
    assert ehfdi(["demo", "--scenario", "L1_cleared", "--no-record", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "fault status changes" in text and "cleared" in text
    data = json.loads(out.read_text())
    (episode,) = data["faults"]
    assert episode["id"] == "L1" and episode["onset_s"] == 8.0
    assert 8.0 < episode["detected_s"] < episode["isolated_s"] < episode["cleared_s"] < 18.0
    assert episode["isolated_as"] == "INTERNAL_LEAKAGE" and episode["cleared_s"] > 12.0
    changes = data["fault_status_changes"]
    events = [e for c in changes for e in c["events"]]
    for kind in ("detection", "isolation", "accommodation_on", "accommodation_off", "cleared"):
        assert kind in events, events
    assert events.index("detection") < events.index("isolation") < events.index("cleared")
    assert [c["t_s"] for c in changes] == sorted(c["t_s"] for c in changes)
    assert changes[-1]["detected_class"] == "NONE" and not changes[-1]["alarm"]
