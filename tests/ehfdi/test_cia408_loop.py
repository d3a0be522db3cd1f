"""The CiA 408 profile end to end, frame by frame: the service boots the simulated valve
and runs the same controller, detectors and accommodation on its PDOs. Against the
in-process closed loop (the same plant, seed and one period of command delay, no bus) the
runs must agree: the profile adds scaling and a transport, not different decisions."""

import dataclasses

import pytest

from dbc import cia408 as co
from ehfdi.cia408_loop import run_cia408_loop
from ehfdi.harness import run_closed_loop
from ehfdi.scenario import load_scenario
from ehfdi.wiring import build_axis
from service.events import EventKind

#: the profile's pressures are whole pascals, the closed loop's the simulator's readings:
#: a tracking ratio to it this close to 1 is "the same run"
SAME_RUN_RATIO = 1.05


def _fault_events(events: "list[tuple[float, object]] | tuple") -> list[tuple[float, str]]:
    keep = {EventKind.DETECTION, EventKind.ISOLATION, EventKind.ACCOMMODATION_ON}
    return [(round(t, 3), e.kind.value) for t, e in events if e.kind in keep]  # type: ignore[attr-defined]


@pytest.mark.parametrize("name", ["L1", "V1"])
def test_detection_isolation_and_accommodation_as_in_the_closed_loop(name: str) -> None:
    sc = load_scenario(name)
    r = run_cia408_loop(sc)
    h = run_closed_loop(sc, build_axis(sc).service_cfg)
    assert set(r.service_states) == {"RUNNING"} and set(r.comm_faults) == {"OK"}
    got, want = _fault_events(r.events), _fault_events(h.events)
    assert [k for _, k in got] == [k for _, k in want]
    assert all(abs(a - b) <= 0.005 for (a, _), (b, _) in zip(got, want, strict=True))
    assert r.service.pipeline.monitor is not None and h.pipeline is not None
    assert r.rms(2.0) <= SAME_RUN_RATIO * h.rms(2.0)
    if name == "L1":
        assert any(k == "accommodation_on" for _, k in got)


def test_nmt_stop_gives_the_communication_loss_reaction() -> None:
    """As `cansend 000#0201` does on vcan0: the valve stops its PDOs; the service holds."""
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=3.0)

    def hook(k: int, valve: object) -> None:
        if k == 2000:
            valve.handle(2.0, co.NMT_COB_ID, bytes([co.NMT_STOP, 1]))  # type: ignore[attr-defined]

    r = run_cia408_loop(sc, valve_hook=hook)
    assert r.service_states[1999] == "RUNNING"
    assert r.service_states[-1] == "SAFE_STATE" and r.comm_faults[-1] == "TIMEOUT"
    first = r.service_states.index("SAFE_STATE")
    timeout_s = r.service.cfg.runtime.sensor_timeout_s
    assert 2000 + timeout_s / 1e-3 <= first <= 2000 + timeout_s / 1e-3 + 2
    assert r.device.heartbeat.history[-1] == co.HB_STOPPED


def test_the_valves_heartbeat_stopping_is_a_communication_loss() -> None:
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=3.0)

    def hook(k: int, valve: object) -> None:
        if k == 1500:
            valve.faults.heartbeat_stopped = True  # type: ignore[attr-defined]

    r = run_cia408_loop(sc, valve_hook=hook)
    assert r.service_states[1500] == "RUNNING" and r.service_states[-1] == "SAFE_STATE"
    first = r.service_states.index("SAFE_STATE")
    # the last heartbeat before the stop, then the device port's heartbeat timeout
    assert 1500 < first <= 1500 + (r.device.heartbeat_timeout_s + 0.05) / 1e-3 + 10


@pytest.mark.parametrize("cycle_periods", [2])
def test_longer_sync_cycles_track(cycle_periods: int) -> None:
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=6.0)
    r = run_cia408_loop(sc, cycle_periods=cycle_periods)
    one = run_cia408_loop(sc)
    assert set(r.service_states) == {"RUNNING"}
    assert r.valve.stats.syncs == pytest.approx(6000 / cycle_periods, abs=1)
    # tracking degrades with the cycle (the controller is tuned for 1 ms) but stays bounded
    assert r.rms(2.0) < 10 * one.rms(2.0)


def test_a_cia408_demo_log_has_its_canopen_topics_and_replays_to_match(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from mcap.reader import make_reader

    from ehfdi.demo import run_scenario_cia408
    from service.recording.replay import replay

    sc = dataclasses.replace(load_scenario("L1"), duration_s=10.0)
    log = tmp_path / "l1.mcap"
    summary = run_scenario_cia408(sc, record=log)
    assert summary.profile == "cia408" and summary.recorder_dropped == 0
    assert [f["isolated_as"] for f in summary.faults] == ["INTERNAL_LEAKAGE"]
    with log.open("rb") as fh:
        reader = make_reader(fh)
        summ = reader.get_summary()
        assert summ is not None
        topics = {c.topic for c in summ.channels.values()}
        attachments = {a.name for a in reader.iter_attachments()}
    assert {"/decoded/CO_SYNC", "/decoded/CO_TPDO1", "/decoded/CO_TPDO2",
            "/decoded/CO_RPDO1", "/decoded/CO_HEARTBEAT", "/decoded/SERVICE_STATUS"} <= topics
    assert "/decoded/SENSOR_DATA" not in topics  # 0x181 is the valve's TPDO1 here
    assert {"cia408_link.json", "valve_dictionary.eds"} <= attachments
    result = replay(log)
    assert result.match, result


def test_a_jammed_spool_is_isolated_from_the_spool_reading_and_the_axis_held() -> None:
    """The spool actual value (TPDO1) is a measurement of its own: a spool that sticks is a
    valve fault the service sees before the valve's own 30 ms monitor raises its EMCY."""
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=10.0)

    def hook(k: int, valve: object) -> None:
        if k == 8000:
            valve.faults.spool_jammed = valve.spool_actual()  # type: ignore[attr-defined]

    r = run_cia408_loop(sc, valve_hook=hook)
    got = _fault_events(r.events)
    assert [k for _, k in got] == ["detection", "isolation"]
    t_iso = got[1][0]
    assert 8.0 < t_iso < 8.5
    last = r.service.fault_history[-1]
    assert last.isolated == "VALVE_SPOOL_FAULT" and last.detected_class == "VALVE"
    assert "safe_stop" in r.service.fault_history[0].events
    # the valve's own monitor follows (EMCY 0x8301), after the service's isolation
    assert [c for _, c in r.valve.stats.emcy_log] == [co.EMCY_SPOOL_CONTROL_DEVIATION]
    assert r.valve.stats.emcy_log[0][0] > t_iso


@pytest.mark.parametrize("w,z", [(400.0, 0.9), (800.0, 0.5)])
def test_no_spool_fault_on_valves_at_the_corners_of_the_realism_box(w: float, z: float) -> None:
    sc = load_scenario("point_to_point")
    sc = dataclasses.replace(sc, duration_s=8.0, plant=dataclasses.replace(
        sc.plant, valve_natural_frequency_rad_per_s=w, valve_damping_ratio=z))
    r = run_cia408_loop(sc)
    assert _fault_events(r.events) == []
