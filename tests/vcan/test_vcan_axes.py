"""Two axes on vcan0: one `ehfdi service --axes` process and one `ehfdi sim-node --axes 2`
process on the real SocketCAN stack (docs/multi_axis.md).

The session (module fixture): ``candump -L``, then the service with an axes file of two
axes (the shipped config, sensor timeout relaxed for the emulated CPU), then a lockstep
sim node simulating node ids 1 and 2 for AXES_PERIODS periods, axis 2 running a scenario
with a P1 sensor bias from ONSET_S; SIGINT to the service and candump once the node has
stopped by itself. Simulated time only, as in tests/vcan/test_vcan.py.
"""

import re
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from vcan.session import CLI, REPO, STARTUP_S, Capture, Session

AXES_PERIODS = 3200
ONSET_S = 2.2  # after restart_quiet_s (2 s: no alarm while the loop settles)


def _write_configs(d: Path) -> tuple[Path, Path, Path]:
    service = yaml.safe_load((REPO / "config" / "service.yaml").read_text())
    service["runtime"]["sensor_timeout_s"] = 10.0
    (d / "service.yaml").write_text(yaml.safe_dump(service, sort_keys=False))
    axes = d / "axes.yaml"
    axes.write_text("base: service.yaml\naxes:\n  - node_id: 1\n  - node_id: 2\n")
    node = yaml.safe_load((REPO / "config" / "sim_node.yaml").read_text())
    node["plant"] = str(REPO / "config" / "plant.yaml")
    node["timing"]["lockstep_timeout_s"] = 60.0
    node_path = d / "sim_node.yaml"
    node_path.write_text(yaml.safe_dump(node, sort_keys=False))
    scenario = d / "s1_axis2.yaml"
    scenario.write_text("name: s1_axis2\nduration_s: 4.0\ntrajectory: {kind: sine, "
                        "amplitude_m: 0.05, frequency_hz: 0.5, taper_s: 1.0}\n"
                        f"faults: [{{id: S1, onset_s: {ONSET_S}}}]\n")
    return axes, node_path, scenario


@pytest.fixture(scope="module")
def axes_session(channel: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Session]:
    d = tmp_path_factory.mktemp("vcan_axes")
    s = Session(d, Capture(d / "candump.log"))
    axes, node_cfg, scenario = _write_configs(d)
    bus = ["-i", "socketcan", "-c", channel]
    try:
        candump = s.start("candump", ["stdbuf", "-oL", "candump", "-L", channel], s.capture.path)
        service = s.start("service", [*CLI, "service", "--axes", str(axes), "--record",
                                      str(d / "svc.mcap"), *bus])
        s.wait_for("service start", lambda: "axes on" in service.stderr(), [service, candump],
                   STARTUP_S)
        node = s.start("sim-node", [*CLI, "sim-node", "--lockstep", "--axes", "2",
                                    "--scenario", "healthy", "--axis-scenario",
                                    f"2={scenario}", "--config", str(node_cfg),
                                    "--duration", str(AXES_PERIODS * 1e-3), *bus])
        s.wait_for("the node's end", lambda: node.popen.poll() is not None,
                   [service, candump], STARTUP_S + 4 * STARTUP_S)
        s.rc["sim-node"] = node.popen.returncode
        s.stop(service)
        s.stop(candump, 60.0)
        s.capture.poll()
        yield s
    finally:
        s.kill_remaining()


def test_both_axes_close_their_loops_on_their_own_ids(axes_session: Session) -> None:
    """Every period of both axes answered, each axis on its node-id ids (0x181/0x201 and
    0x182/0x202), and a frame of axis 2 decodes only with axis 2's codec."""
    from dbc.codec import Codec
    from dbc.messages import SensorData, ValveCommand

    s = axes_session
    assert s.rc["sim-node"] == 0 and s.rc["service"] == 0, s.report()
    err = s.procs["sim-node"].stderr()
    for k in (1, 2):
        m = re.search(rf"sim-node: axis {k}: commands_ok=(\d+) watchdog_trips=(\d+)", err)
        assert m is not None and int(m[1]) >= AXES_PERIODS - 2 and int(m[2]) == 0, s.report()
    one, two = Codec.for_node(1), Codec.for_node(2)
    for codec in (one, two):
        sensors = s.capture.of(codec.frame_id("SENSOR_DATA"))
        commands = s.capture.of(codec.frame_id("VALVE_CMD"))
        assert len(sensors) >= AXES_PERIODS and len(commands) >= AXES_PERIODS - 2, s.report()
    frame = s.capture.of(0x202)[1000]
    assert isinstance(two.decode(frame.can_id, frame.data), ValveCommand)
    assert not isinstance(one.decode(frame.can_id, frame.data), ValveCommand)
    sensor = s.capture.of(0x182)[1000]
    assert isinstance(two.decode(sensor.can_id, sensor.data), SensorData)


def test_the_fault_on_axis_2_is_detected_there_and_nowhere_else(axes_session: Session) -> None:
    """Axis 2's P1 bias: detected after its onset in axis 2's log and FAULT_STATUS (0x091);
    axis 1 makes no decision and its FAULT_STATUS (0x090) reports nothing."""
    from dbc.codec import Codec
    from dbc.messages import DetectedClass, FaultStatus
    from service.recording import schemas
    from service.recording.reader import read_log

    s = axes_session
    err = s.procs["service"].stderr()
    decisions = {int(m[1]): int(m[2]) for m in
                 re.finditer(r"service: axis (\d) stopped .* decisions=(\d+)", err)}
    assert decisions.get(1) == 0 and decisions.get(2, 0) >= 1, s.report()
    for k in (1, 2):
        log = read_log(s.dir / f"svc.axis{k}.mcap", {schemas.TOPIC_EVENTS})
        assert log.recovery.complete, (k, log.recovery)
        found = [m.data for m in log.messages(schemas.TOPIC_EVENTS)
                 if m.data["kind"] in ("detection", "isolation")]
        if k == 1:
            assert not found, found
        else:
            assert found and all(e["t_s"] >= ONSET_S for e in found), found
            assert found[0]["t_s"] <= ONSET_S + 1.0, found
    for k, detected in ((1, False), (2, True)):
        codec = Codec.for_node(k)
        status = [codec.decode(f.can_id, f.data)
                  for f in s.capture.of(codec.frame_id("FAULT_STATUS"))]
        assert status and all(isinstance(x, FaultStatus) for x in status), (k, status[:3])
        seen = any(isinstance(x, FaultStatus) and x.detected_class is not DetectedClass.NONE
                   for x in status)
        assert seen is detected, (k, status[-3:])
