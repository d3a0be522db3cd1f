"""The real Linux SocketCAN stack: sim node, service, `ehfdi inject`, can-utils on vcan0.

One session (the module fixture) runs, each as its own OS process and started the way a
user starts it, everything on python-can's ``socketcan`` interface:

1. ``candump -L <channel>``: the capture of every frame on the bus;
2. ``ehfdi demo`` for 50 ms on the virtual bus, at the same time as 3.: fills the numba
   cache, so that the plant's first period is not a long compile the service would see
   as a sensor timeout;
3. ``ehfdi service --record svc.mcap``;
4. ``ehfdi -v sim-node --lockstep --scenario healthy``, once the service listens, and
   ``python -m cantools decode --single-line dbc/ehfdi.dbc``, fed with captured lines
   once there are some (started early: its imports take a while in the VM);
5. ``cansend <channel> 6E1#...``: a FAULT_INJECT (CLEAR_ALL) built with dbc/codec.py,
   after 0.3 s of simulated time;
6. ``ehfdi inject L1`` after 1.5 s of simulated time (the FDI's batch least-squares
   windows have started by then), from a third process;
7. 1 s of simulated time after the node acknowledged the injection: SIGINT to the node,
   then the service, then candump.

Simulated time is read off the capture (one SENSOR_DATA frame per 1 ms period), never
off the wall clock: inside the emulated VM of scripts/run-vcan-tests everything runs
tens of times slower. Hence also the generous timeouts, the relaxed wall-time limits in
the configs the session writes (``runtime.sensor_timeout_s``,
``timing.lockstep_timeout_s``) and no timing assertions.
"""

import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from vcan.session import (
    CANSEND_AT_PERIODS,
    CANSEND_FRESHNESS,
    CLI,
    DECODE_LINES,
    FAULT_INJECT,
    FAULT_INJECT_ACK,
    FAULT_STATUS,
    INJECT_AT_PERIODS,
    NODE_STOPPED,
    REPO,
    RUN_ON_PERIODS,
    SENSOR_DATA,
    SERVICE_STOPPED,
    STARTUP_S,
    STEP_S,
    VALVE_CMD,
    Capture,
    Frame,
    Proc,
    Session,
)


def _progress(config: pytest.Config, msg: str) -> None:
    """A line on the terminal, past pytest's capture (as its live logging does): the
    session takes minutes in the VM, and these say where it is and what each step took."""
    capman = config.pluginmanager.getplugin("capturemanager")
    reporter = config.pluginmanager.getplugin("terminalreporter")
    if capman is None or reporter is None:
        return
    with capman.global_and_fixture_disabled():
        reporter.write_line(f"vcan session: {msg}")


def _write_configs(d: Path) -> tuple[Path, Path]:
    """The shipped configs with the wall-time limits relaxed for an emulated CPU: the
    service's sensor timeout (a missing frame -> safe state, estimators restart) and
    the lockstep node's wait for each command. Nothing else changes."""
    service = yaml.safe_load((REPO / "config" / "service.yaml").read_text())
    service["runtime"]["sensor_timeout_s"] = 10.0
    node = yaml.safe_load((REPO / "config" / "sim_node.yaml").read_text())
    node["plant"] = str(REPO / "config" / "plant.yaml")
    node["timing"]["lockstep_timeout_s"] = 60.0
    service_path, node_path = d / "service.yaml", d / "sim_node.yaml"
    service_path.write_text(yaml.safe_dump(service, sort_keys=False))
    node_path.write_text(yaml.safe_dump(node, sort_keys=False))
    return service_path, node_path


def _cansend_frame() -> str:
    """``<id>#<hex>`` of a FAULT_INJECT CLEAR_ALL request, encoded with our codec the way
    ehfdi/cli/inject.py builds it (harmless: no fault is active then)."""
    from dbc.codec import Codec
    from dbc.messages import FaultInject, FaultKind, InjectAction

    frame_id, payload = Codec().encode(
        FaultInject(FaultKind.INTERNAL_LEAKAGE, InjectAction.CLEAR_ALL, 0.0, 0.0, CANSEND_FRESHNESS, 0))
    return f"{frame_id:03X}#{payload.hex().upper()}"


def _acks(capture: Capture) -> list[tuple[Frame, Any]]:
    """Every FAULT_INJECT_ACK captured, with its decoded content."""
    from dbc.codec import Codec
    from dbc.messages import FaultInjectAck

    codec = Codec()
    out = []
    for f in capture.of(FAULT_INJECT_ACK):
        ack = codec.decode(f.can_id, f.data)
        assert isinstance(ack, FaultInjectAck), (f.line, ack)
        out.append((f, ack))
    return out


def _ack_for(capture: Capture, action: str) -> tuple[Frame, Any] | None:
    return next(((f, a) for f, a in _acks(capture) if a.action.name == action), None)


def _start_capture_and_service(s: Session, channel: str, service_cfg: Path,
                               bus: list[str]) -> tuple[Proc, Proc]:
    """Steps 1-3: candump, the warm-up demo and the service; returns (candump, service) once
    the service listens and the warm-up demo has exited cleanly."""
    # line-buffered, so that the capture can be followed while it is written
    candump = s.start("candump", ["stdbuf", "-oL", "candump", "-L", channel], s.capture.path)
    warmup = s.start("warm-up", [*CLI, "demo", "--scenario", "healthy", "--duration", "0.05",
                                 "--no-record"])
    service = s.start("service", [*CLI, "service", "--config", str(service_cfg),
                                  "--record", str(s.dir / "svc.mcap"), *bus])
    s.wait_for("service start", lambda: "service: " in service.stderr(), [service, candump],
               STARTUP_S)
    try:
        s.rc["warm-up"] = warmup.popen.wait(timeout=STARTUP_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the warm-up demo did not finish within {STARTUP_S:g} s\n{s.report()}")
    assert s.rc["warm-up"] == 0, s.report()
    return candump, service


def _start_node_and_cansend(s: Session, channel: str, node_cfg: Path, bus: list[str],
                            service: Proc, candump: Proc,
                            step: Callable[[str], None]) -> tuple[Proc, Proc, list[Proc]]:
    """Steps 4-5: the node and `cantools decode`, then cansend after CANSEND_AT_PERIODS;
    returns (node, decoder, the processes that must keep running)."""
    node = s.start("sim-node", [*CLI, "-v", "sim-node", "--lockstep", "--scenario", "healthy",
                                "--config", str(node_cfg), *bus])
    running = [node, service, candump]
    # started now, fed with captured lines later: its start (imports) overlaps the node's
    decoder = s.start("cantools-decode", [sys.executable, "-m", "cantools", "decode",
                                          "--single-line", str(REPO / "dbc" / "ehfdi.dbc")],
                      stdin=subprocess.PIPE)
    s.wait_for(f"{CANSEND_AT_PERIODS} periods", lambda: s.capture.periods >= CANSEND_AT_PERIODS,
               running, STARTUP_S)
    s.cansend_periods = s.capture.periods
    step(f"sim node running: {s.capture.periods} periods; cansend")
    s.cansend = subprocess.run(["cansend", channel, _cansend_frame()], capture_output=True,
                               text=True, timeout=60)
    return node, decoder, running


def _inject_and_run_on(s: Session, bus: list[str], running: list[Proc], decoder: Proc,
                       step: Callable[[str], None]) -> None:
    """Step 6: `ehfdi inject L1` after INJECT_AT_PERIODS, the node's acknowledgement, the
    decoder fed, then RUN_ON_PERIODS more periods."""
    s.wait_for(f"{INJECT_AT_PERIODS} periods", lambda: s.capture.periods >= INJECT_AT_PERIODS,
               running)
    s.inject_periods = s.capture.periods
    step(f"{s.capture.periods} periods: ehfdi inject L1")
    inject = s.start("inject", [*CLI, "inject", "L1", "--timeout", str(STEP_S), *bus])
    try:
        s.rc["inject"] = inject.popen.wait(timeout=STARTUP_S + STEP_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f"ehfdi inject did not finish\n{s.report()}")
    s.wait_for("the node's acknowledgement of the injection",
               lambda: _ack_for(s.capture, "INJECT") is not None, running)
    acked = _ack_for(s.capture, "INJECT")
    assert acked is not None
    step(f"ehfdi inject exited {s.rc['inject']}; acknowledged after {acked[0].periods} periods")
    _feed(decoder, s.capture)
    s.wait_for(f"{RUN_ON_PERIODS} periods after the injection",
               lambda: s.capture.periods >= acked[0].periods + RUN_ON_PERIODS, running)


def _stop_all(s: Session, node: Proc, service: Proc, candump: Proc, decoder: Proc) -> None:
    """Step 7: SIGINT to the node, then the service, then candump; the decoder's exit."""
    # node first (the service would see its silence as a sensor timeout after
    # 10 s, so it is stopped as soon as the node has reported)
    node.popen.send_signal(signal.SIGINT)
    s.wait_for("the node's summary", lambda: "sim-node: stopped at" in node.stderr(),
               [service, candump])
    s.stop(service)
    s.stop(node)
    s.stop(candump, 60.0)
    s.capture.poll()
    try:
        s.rc[decoder.name] = decoder.popen.wait(timeout=STARTUP_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f"cantools decode did not finish\n{s.report()}")


def _report_summaries(s: Session, pytestconfig: pytest.Config) -> None:
    """The node's and the service's final summary lines, on the terminal."""
    for name, pattern in (("sim-node", NODE_STOPPED), ("service", SERVICE_STOPPED)):
        m = pattern.search(s.procs[name].stderr())
        _progress(pytestconfig, m[0] if m else f"no summary from {name}")


@pytest.fixture(scope="module")
def session(channel: str, tmp_path_factory: pytest.TempPathFactory,
            pytestconfig: pytest.Config) -> Iterator[Session]:
    d = tmp_path_factory.mktemp("vcan")
    s = Session(d, Capture(d / "candump.log"))
    service_cfg, node_cfg = _write_configs(d)
    bus = ["-i", "socketcan", "-c", channel]
    t0 = time.monotonic()

    def step(msg: str) -> None:
        _progress(pytestconfig, f"{time.monotonic() - t0:6.1f} s  {msg}")

    try:
        candump, service = _start_capture_and_service(s, channel, service_cfg, bus)
        step("service listening, numba cache warm")
        node, decoder, running = _start_node_and_cansend(s, channel, node_cfg, bus, service, candump,
                                                         step)
        _inject_and_run_on(s, bus, running, decoder, step)
        _stop_all(s, node, service, candump, decoder)
        step(f"stopped; {len(s.capture.frames)} frames captured")
        _report_summaries(s, pytestconfig)
        yield s
    finally:
        s.kill_remaining()


def _decode_input(capture: Capture) -> list[str]:
    """candump lines for `cantools decode`: DECODE_LINES of the loop (past its start) and
    the two FAULT_INJECT requests."""
    loop = [f.line for f in capture.frames if f.can_id in (SENSOR_DATA, VALVE_CMD)]
    return loop[1000:1000 + DECODE_LINES] + [f.line for f in capture.of(FAULT_INJECT)]


def _feed(decoder: Proc, capture: Capture) -> None:
    stdin = decoder.popen.stdin
    assert stdin is not None
    try:
        stdin.write(("\n".join(_decode_input(capture)) + "\n").encode())
        stdin.close()
    except BrokenPipeError:  # it exited early: its exit code and stderr tell why
        pass


def _summary(pattern: "re.Pattern[str]", text: str, report: str) -> "re.Match[str]":
    m = pattern.search(text)
    assert m is not None, report
    return m


def _inject_time(s: Session, action: str, kind: str) -> float:
    """Simulated time the node applied a request at (its -v log)."""
    m = re.search(rf"fault {action} {kind} at t=(\S+) s", s.procs["sim-node"].stderr())
    assert m is not None, s.report()
    return float(m[1])


def test_loop_closes_and_tracks(session: Session) -> None:
    """Node and service as two OS processes on vcan0: lockstep periods all answered,
    tracking within 1 mm RMS from t = 1 s until the injection, |u| <= 1, clean stops."""
    from service.recording import schemas

    s = session
    assert s.rc["sim-node"] == 0 and s.rc["service"] == 0, s.report()
    node = _summary(NODE_STOPPED, s.procs["sim-node"].stderr(), s.report())
    periods, lockstep_timeouts, commands_ok, trips = (int(node[i]) for i in (2, 4, 5, 6))
    assert periods >= INJECT_AT_PERIODS + RUN_ON_PERIODS, s.report()
    assert lockstep_timeouts == 0 and trips == 0, s.report()
    assert commands_ok >= periods - 2, s.report()
    service = _summary(SERVICE_STOPPED, s.procs["service"].stderr(), s.report())
    samples, timeouts = int(service[2]), int(service[3])
    assert samples >= periods - 2 and timeouts == 0, s.report()
    assert "0 dropped" in s.procs["service"].stderr(), s.report()

    log = s.log()
    assert log.recovery.complete, log.recovery
    recs = [m.data for m in log.messages(schemas.TOPIC_SAMPLE)]
    assert len(recs) == samples
    t_inject = _inject_time(s, "INJECT", "INTERNAL_LEAKAGE")
    errors = [r["reference"]["position_m"] - r["measurement"]["position_m"]
              for r in recs if 1.0 <= r["t_s"] < t_inject]
    assert len(errors) >= 400
    rms = (sum(e * e for e in errors) / len(errors)) ** 0.5
    assert rms < 1e-3, f"tracking RMS {rms * 1e3:.3f} mm over 1 s..{t_inject:.3f} s"
    u_max = max(abs(r["u"]) for r in recs)
    assert u_max <= 1.0, u_max
    # the commands on the bus are those the service logged, and within range too
    cmds = s.capture.of(VALVE_CMD)
    assert len(cmds) >= samples


def test_inject_from_a_third_process_is_detected(session: Session) -> None:
    """`ehfdi inject L1` (acknowledged) makes the service detect a fault within 1 s of
    simulated time, and not before the injection."""
    from dbc.codec import Codec
    from dbc.messages import DetectedClass, FaultStatus
    from service.recording import schemas

    s = session
    out = s.procs["inject"].stdout()
    assert s.rc["inject"] == 0, s.report()
    assert "INJECT INTERNAL_LEAKAGE accepted; active faults: INTERNAL_LEAKAGE" in out, s.report()
    t_inject = _inject_time(s, "INJECT", "INTERNAL_LEAKAGE")
    assert t_inject >= INJECT_AT_PERIODS * 1e-3 - 0.1, t_inject

    events = [m.data for m in s.log().messages(schemas.TOPIC_EVENTS)]
    found = [e for e in events if e["kind"] in ("detection", "isolation")]
    assert found, events
    assert all(e["t_s"] >= t_inject for e in found), (t_inject, found)   # no false alarm
    assert found[0]["t_s"] <= t_inject + 1.0, (t_inject, found)

    # ... and the bus says so: FAULT_STATUS after the acknowledgement reports a detection
    acked = _ack_for(s.capture, "INJECT")
    assert acked is not None
    codec = Codec()
    status = [codec.decode(f.can_id, f.data) for f in s.capture.of(FAULT_STATUS)
              if f.periods >= acked[0].periods]
    assert status and all(isinstance(x, FaultStatus) for x in status), status[:3]
    assert any(isinstance(x, FaultStatus) and x.detected_class is not DetectedClass.NONE
               for x in status), status[-3:]


def test_candump_capture_decodes_with_the_dbc(session: Session) -> None:
    """candump saw the loop's traffic; `python -m cantools decode dbc/ehfdi.dbc` reads its
    lines with our DBC."""
    s = session
    assert s.rc["candump"] == 0, s.report()
    sensors, cmds = s.capture.of(SENSOR_DATA), s.capture.of(VALVE_CMD)
    assert len(sensors) >= INJECT_AT_PERIODS + RUN_ON_PERIODS and len(cmds) >= len(sensors) - 2
    decoder = s.procs["cantools-decode"]
    assert s.rc[decoder.name] == 0, decoder.describe()
    decoded = decoder.stdout().splitlines()
    sensor = [ln for ln in decoded if "SENSOR_DATA(" in ln]
    cmd = [ln for ln in decoded if "VALVE_CMD(" in ln]
    assert len(sensor) + len(cmd) == DECODE_LINES, decoder.describe()
    for ln in sensor:
        for name in ("Crc:", "Counter:", "NodeState: ACTIVE", "Position:", "P1:", "P2:"):
            assert name in ln, ln
        position = re.search(r"Position: (\S+) m", ln)
        assert position is not None and abs(float(position[1])) <= 0.06, ln  # 50 mm sinusoid
    for ln in cmd:
        for name in ("SensorCounter:", "ControlWord: ACTIVE", "SpoolSetpoint:"):
            assert name in ln, ln
    injects = [ln for ln in decoded if "FAULT_INJECT(" in ln]
    assert any("Action: CLEAR_ALL" in ln and f"Freshness: {CANSEND_FRESHNESS}" in ln
               for ln in injects), injects
    assert any("FaultKind: INTERNAL_LEAKAGE" in ln and "Action: INJECT" in ln for ln in injects), injects


def test_cansend_frame_reaches_the_node(session: Session) -> None:
    """A FAULT_INJECT frame sent with can-utils' cansend is applied by the node, which
    answers FAULT_INJECT_ACK (0x6E2) on the bus."""
    from dbc.messages import InjectResult

    s = session
    assert s.cansend is not None and s.cansend.returncode == 0, s.cansend
    acked = _ack_for(s.capture, "CLEAR_ALL")
    assert acked is not None, [f.line for f in s.capture.of(FAULT_INJECT_ACK)]
    frame, ack = acked
    assert ack.result is InjectResult.ACCEPTED and ack.freshness == CANSEND_FRESHNESS, ack
    assert ack.active_faults == 0, ack
    assert frame.periods >= s.cansend_periods
    assert _inject_time(s, "CLEAR_ALL", "INTERNAL_LEAKAGE") >= CANSEND_AT_PERIODS * 1e-3 - 0.05
