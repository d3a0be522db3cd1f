"""The CiA 408 profile end to end, frame by frame: the service boots the simulated valve
and runs the same controller, detectors and accommodation on its PDOs. Against the
in-process closed loop (the same plant, seed and one period of command delay, no bus) the
runs must agree: the profile adds scaling and a transport, not different decisions."""

import dataclasses
from collections.abc import Callable

import canopen
import pytest
from support import seed_policy

from dbc import cia408 as co
from ehfdi.cia408_loop import run_cia408_loop
from ehfdi.harness import run_closed_loop
from ehfdi.scenario import load_scenario
from ehfdi.wiring import build_axis
from service.config import ServiceConfig
from service.events import EventKind
from sim_node.cia408_valve import CiA408Valve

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


def _nmt_at(k_at: int, command: int) -> "Callable[[int, CiA408Valve], None]":
    """A valve hook: the NMT ``command`` to node 1 at period ``k_at`` (as another master or
    `cansend 000#<cc>01` would send it)."""
    def hook(k: int, valve: CiA408Valve) -> None:
        if k == k_at:
            valve.handle(k * 1e-3, co.NMT_COB_ID, bytes([command, 1]))

    return hook


def test_nmt_stop_gives_the_communication_loss_reaction() -> None:
    """As `cansend 000#0201` does on vcan0: the valve stops its PDOs; the service holds."""
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=3.0)

    r = run_cia408_loop(sc, valve_hook=_nmt_at(2000, co.NMT_STOP))
    assert r.service_states[1999] == "RUNNING"
    assert r.service_states[-1] == "SAFE_STATE" and r.comm_faults[-1] == "TIMEOUT"
    first = r.service_states.index("SAFE_STATE")
    timeout_s = r.service.cfg.runtime.sensor_timeout_s
    assert 2000 + timeout_s / 1e-3 <= first <= 2000 + timeout_s / 1e-3 + 2
    assert r.device.heartbeat.history[-1] == co.HB_STOPPED


def test_a_valve_that_resets_mid_run_is_a_communication_loss_and_stays_down() -> None:
    """A valve reset (power dip, another master's NMT reset) comes back PRE-OPERATIONAL
    with its dictionary's defaults: no PDOs, so the sensor timeout's reaction. The service
    does not boot it again on its own (docs/cia408.md, "Fault reactions"): the operator
    restarts the service, which runs the whole boot with its checks."""
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=3.0)

    r = run_cia408_loop(sc, valve_hook=_nmt_at(2000, co.NMT_RESET_NODE))
    assert r.service_states[1999] == "RUNNING"
    first = r.service_states.index("SAFE_STATE")
    timeout_s = r.service.cfg.runtime.sensor_timeout_s
    assert 2000 + timeout_s / 1e-3 <= first <= 2000 + timeout_s / 1e-3 + 2
    assert set(r.service_states[first:]) == {"SAFE_STATE"}
    # the boot's reset and this one
    assert r.valve.nmt_state == "PRE-OPERATIONAL" and r.valve.stats.resets == 2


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


#: healthy tracking RMS at a longer SYNC cycle over the 1 ms one's, bounds for the measured
#: 1.17x (2 ms) and 2.50x (5 ms) on the reference run (docs/cia408.md, "Cycle times"): the
#: controller keeps its 1 ms gains, so a longer cycle costs tracking but not stability
TRACKING_FACTOR = {2: 1.3, 5: 3.0}
#: a longer cycle quantises the decisions' times and stretches their persistence counts
#: (samples) by the cycle: measured within 0.2 s of the 1 ms cycle's on the catalogue
DECISION_SLACK_S = 0.3


@pytest.mark.parametrize("cycle_periods", [2, 5])
def test_longer_sync_cycles_track(cycle_periods: int) -> None:
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=6.0)
    r = run_cia408_loop(sc, cycle_periods=cycle_periods)
    one = run_cia408_loop(sc)
    assert set(r.service_states) == {"RUNNING"} and r.valve.stats.emcys == 0
    assert r.valve.stats.syncs == pytest.approx(6000 / cycle_periods, abs=1)
    # one sample per SYNC: the service's sample period is the cycle
    assert r.service.samples == pytest.approx(6000 / cycle_periods, abs=2)
    assert r.rms(2.0) < TRACKING_FACTOR[cycle_periods] * one.rms(2.0)


def _decisions(events: "list[tuple[float, object]]") -> list[tuple[float, str, str]]:
    keep = {EventKind.DETECTION, EventKind.ISOLATION, EventKind.ACCOMMODATION_ON,
            EventKind.SAFE_STOP}
    return [(t, e.kind.value, e.detail) for t, e in events  # type: ignore[attr-defined]
            if e.kind in keep]  # type: ignore[attr-defined]


@pytest.mark.parametrize("name", ["L1", "V1", "C1", "S1"])
def test_a_5_ms_cycle_detects_and_isolates_as_the_1_ms_cycle(name: str, cfg: ServiceConfig) -> None:
    """The detectors and the accommodation at 5 ms as at 1 ms, under the seed's policy
    (every isolation accommodated, no active tests: those at a 5 ms cycle are not compared
    here)."""
    sc, seed = load_scenario(name), seed_policy(cfg)
    five = run_cia408_loop(sc, service=seed, cycle_periods=5)
    one = run_cia408_loop(sc, service=seed)
    got, want = _decisions(five.events), _decisions(one.events)
    assert [(k, d) for _, k, d in got] == [(k, d) for _, k, d in want]
    slack = [abs(a - b) for (a, _, _), (b, _, _) in zip(got, want, strict=True)]
    if name == "S1":
        # the step's fast path does not confirm at 5 ms: the observer bank isolates the
        # same bias, 1.4 s later (measured; docs/cia408.md, "Cycle times")
        assert slack[0] <= DECISION_SLACK_S and max(slack) <= 2.0
    else:
        assert max(slack) <= DECISION_SLACK_S


def test_a_cia408_demo_log_has_its_canopen_topics_and_replays_to_match(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from mcap.reader import make_reader

    from ehfdi.demo import run_scenario_cia408
    from ehfdi.profiles import replay

    sc = dataclasses.replace(load_scenario("L1"), duration_s=10.0)
    log = tmp_path / "l1.mcap"
    summary = run_scenario_cia408(sc, record=log)
    assert summary.profile == "cia408" and summary.counts.recorder_dropped == 0
    assert [f["isolated_as"] for f in summary.faults] == ["INTERNAL_LEAKAGE"]
    with log.open("rb") as fh:
        reader = make_reader(fh)
        summ = reader.get_summary()
        assert summ is not None
        topics = {c.topic for c in summ.channels.values()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    assert {"/decoded/CO_SYNC", "/decoded/CO_TPDO1", "/decoded/CO_TPDO2",
            "/decoded/CO_RPDO1", "/decoded/CO_HEARTBEAT", "/decoded/SERVICE_STATUS"} <= topics
    assert "/decoded/SENSOR_DATA" not in topics  # 0x181 is the valve's TPDO1 here
    assert {"cia408_link.json", "valve_dictionary.eds", "valve_configuration.dcf"} <= set(
        attachments)
    # the configuration as a DCF canopen reads back: node id and the boot's downloads
    dcf = tmp_path / "valve.dcf"
    dcf.write_bytes(attachments["valve_configuration.dcf"])
    od = canopen.import_od(str(dcf))
    assert od.node_id == 1
    assert od[co.PRODUCER_HEARTBEAT].value == 50 and od[co.DEVICE_MODE].value == 1
    assert od[co.SYNC_COUNTER_OVERFLOW].value == 16 and od[co.TPDO1_COMM][2].value == 1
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


def test_a_missed_cycle_makes_the_next_sample_a_late_one_and_no_fault() -> None:
    """Every 50th cycle's TPDO1 lost on the healthy scenario: each next sample may be a late
    answer (PDOs carry no counter), so the node takes it as a late sample (reconstructions
    restart, no new alarm for fdi.decision.late_quiet_s); the loop tracks and nothing is decided."""
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=4.0)
    r = run_cia408_loop(sc, drop=lambda k, f: k % 50 == 25 and f[0] == co.TPDO1_BASE + 1)
    assert r.device.counts.missed_cycles == 80
    assert r.service.late_samples == 80
    assert not [e for _, e in r.events if e.kind in (EventKind.DETECTION, EventKind.ISOLATION)]
