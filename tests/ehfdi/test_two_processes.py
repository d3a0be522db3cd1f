"""Sim node, `ehfdi inject` and `ehfdi service` as separate OS processes, over python-can's
udp_multicast bus inside a private network namespace (loopback only: nothing leaves the
machine)."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from support import REPO

GROUP = "239.74.163.2"
# in a private network namespace: multicast on loopback only, then the CLI as $EHFDI
NETNS = f"""set -e
ip link set lo up
ip link set lo multicast on
ip route add 224.0.0.0/4 dev lo
EHFDI="{sys.executable} -m ehfdi.cli.main"
"""

SCRIPT = NETNS + f"""
$EHFDI sim-node --lockstep -i udp_multicast -c {GROUP} 2>node.err &
NODE=$!
sleep 3
set +e
$EHFDI inject L1 --timeout 5 -i udp_multicast -c {GROUP}; echo "inject=$?"
$EHFDI inject L1 --clear --timeout 5 -i udp_multicast -c {GROUP}; echo "clear=$?"
kill -INT $NODE; wait $NODE; echo "node=$?"
cat node.err
"""


LOOP_SCRIPT = NETNS + f"""
$EHFDI service --record service.mcap -i udp_multicast -c {GROUP} 2>service.err &
SERVICE=$!
for i in $(seq 600); do grep -q "^service: " service.err && break; sleep 0.1; done
set +e
$EHFDI sim-node --lockstep --scenario healthy --duration 3 -i udp_multicast -c {GROUP} \
    2>node.err; echo "node=$?"
kill -INT $SERVICE; wait $SERVICE; echo "service=$?"
cat node.err service.err
"""


KILL_SCRIPT = NETNS + f"""
$EHFDI service --record service.mcap -i udp_multicast -c {GROUP} 2>service.err &
SERVICE=$!
for i in $(seq 600); do grep -q "^service: " service.err && break; sleep 0.1; done
set +e
$EHFDI sim-node --scenario healthy -i udp_multicast -c {GROUP} 2>node.err &
NODE=$!
# the loop runs once the service's log grows (~0.75 MB per second of samples)
for i in $(seq 1200); do
  [ "$(stat -c %s service.mcap 2>/dev/null || echo 0)" -gt 400000 ] && break; sleep 0.1
done
kill -KILL $SERVICE; wait $SERVICE; echo "service=$?"
sleep 1
kill -INT $NODE; wait $NODE; echo "node=$?"
cat node.err
"""


VALVE_408_SCRIPT = NETNS + f"""
$EHFDI -v sim-node --profile cia408 --node-id 5 --lockstep --scenario healthy \
    -i udp_multicast -c {GROUP} 2>valve.err &
VALVE=$!
for i in $(seq 600); do grep -q "CiA 408 valve" valve.err && break; sleep 0.1; done
set +e
$EHFDI service --profile cia408 --node-id 5 --duration 4 --record service.mcap \
    -i udp_multicast -c {GROUP} 2>service.err; echo "service=$?"
kill -INT $VALVE; wait $VALVE; echo "valve=$?"
$EHFDI service --profile cia408 --node-id 6 -i udp_multicast -c {GROUP} 2>absent.err
echo "absent=$?"
cat valve.err service.err absent.err
"""


AXES_SCRIPT = NETNS + f"""
cat > s1_early.yaml <<'YAML'
name: s1_early
duration_s: 5.0
trajectory: {{kind: sine, amplitude_m: 0.05, frequency_hz: 0.5, taper_s: 1.0}}
faults: [{{id: S1, onset_s: 3.0}}]
YAML
# the shipped two axes; a lockstep node across processes on a loaded machine can pause
# longer than the 5 ms sensor timeout (wall time), which is not what this test is about
cat > axes.yaml <<'YAML'
base: {REPO}/config/service.yaml
axes:
  - {{node_id: 1, runtime: {{sensor_timeout_s: 1.0}}}}
  - {{node_id: 2, runtime: {{sensor_timeout_s: 1.0}}}}
YAML
$EHFDI service --axes axes.yaml --record run.mcap -i udp_multicast -c {GROUP} \
    2>service.err &
SERVICE=$!
for i in $(seq 600); do grep -q "axes on" service.err && break; sleep 0.1; done
set +e
$EHFDI sim-node --lockstep --axes 2 --scenario healthy --axis-scenario 2=s1_early.yaml \
    --duration 5 -i udp_multicast -c {GROUP} 2>node.err; echo "node=$?"
kill -INT $SERVICE; wait $SERVICE; echo "service=$?"
cat node.err service.err
"""


VALVES_408_SCRIPT = NETNS + f"""
cat > axes.yaml <<'YAML'
base: {REPO}/config/service.yaml
axes:
  - {{node_id: 1, device: {{profile: cia408}}, runtime: {{sensor_timeout_s: 1.0}}}}
  - {{node_id: 2, device: {{profile: cia408}}, runtime: {{sensor_timeout_s: 1.0}}}}
YAML
$EHFDI sim-node --profile cia408 --axes 2 --lockstep --cycle-ms 2 --scenario healthy \
    -i udp_multicast -c {GROUP} 2>valves.err &
VALVES=$!
for i in $(seq 600); do grep -q "CiA 408 valve" valves.err && break; sleep 0.1; done
set +e
$EHFDI service --axes axes.yaml --cycle-ms 2 --duration 6 --record run.mcap \
    -i udp_multicast -c {GROUP} 2>service.err; echo "service=$?"
cat > absent.yaml <<'YAML'
base: {REPO}/config/service.yaml
axes:
  - {{node_id: 1, device: {{profile: cia408, boot_timeout_s: 1.0}}}}
  - {{node_id: 9, device: {{profile: cia408, boot_timeout_s: 1.0}}}}
YAML
$EHFDI service --axes absent.yaml --cycle-ms 2 -i udp_multicast -c {GROUP} 2>absent.err
echo "absent=$?"
kill -INT $VALVES; wait $VALVES; echo "valves=$?"
$EHFDI service --axes {REPO}/config/axes_cia408.yaml -i udp_multicast -c {GROUP} \
    2>refused.err; echo "refused=$?"
cat valves.err service.err absent.err refused.err
"""


# a detection or an isolation (a plant or sensor fault decided); a starved loop's
# oscillation reaction (command above 10 Hz while a third of the cycles are missed) is
# the loop's health, not a fault decision
PLANT_DECISION = re.compile(r"fault status: [a-z_, ]*\b(detection|isolation)\b")


def _in_netns(script: str, cwd: Path, timeout_s: float) -> "subprocess.CompletedProcess[str]":
    return subprocess.run(["unshare", "-n", "bash", "-c", script], capture_output=True,
                          text=True, timeout=timeout_s, cwd=cwd,
                          env={"PATH": "/usr/sbin:/usr/bin:/sbin:/bin", "PYTHONPATH": str(REPO)})


def _netns_available() -> bool:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    probe = subprocess.run(["unshare", "-n", "true"], capture_output=True)
    return probe.returncode == 0


@pytest.mark.slow
@pytest.mark.skipif(
    not _netns_available(), reason="needs `unshare -n` (root or user namespaces) and iproute2"
)
def test_inject_across_processes(tmp_path: Path) -> None:
    proc = _in_netns(SCRIPT, tmp_path, 120)
    out = proc.stdout
    assert "INJECT INTERNAL_LEAKAGE accepted; active faults: INTERNAL_LEAKAGE" in out, out + proc.stderr
    assert "inject=0" in out and "clear=0" in out
    assert "node=0" in out and "sim-node: stopped at" in out, out


@pytest.mark.slow
@pytest.mark.skipif(
    not _netns_available(), reason="needs `unshare -n` (root or user namespaces) and iproute2"
)
def test_service_closes_the_loop_across_processes(tmp_path: Path) -> None:
    """`ehfdi service` answers a lockstep sim node in another process: 3000 periods."""
    proc = _in_netns(LOOP_SCRIPT, tmp_path, 180)
    out = proc.stdout
    assert "node=0" in out and "service=0" in out, out + proc.stderr
    node = re.search(r"sim-node: stopped at t=(\S+) s, (\d+) periods.*"
                     r"commands_ok=(\d+) watchdog_trips=(\d+)", out)
    assert node is not None, out
    assert float(node[1]) == 3.0 and int(node[2]) == 3000
    assert int(node[3]) >= 2900 and int(node[4]) == 0, out
    service = re.search(r"service: stopped at .* samples=(\d+) timeouts=(\d+)", out)
    assert service is not None, out
    assert int(service[1]) >= 2900, out
    # `--record`: SIGINT finished the log properly, and it replays exactly
    from ehfdi.profiles import replay
    from service.recording import schemas
    from service.recording.reader import read_log

    log = read_log(tmp_path / "service.mcap", {schemas.TOPIC_SAMPLE})
    assert log.recovery.complete, log.recovery
    assert len(log.messages(schemas.TOPIC_SAMPLE)) == int(service[1])
    assert "0 dropped" in out, out
    assert replay(tmp_path / "service.mcap").match


@pytest.mark.slow
@pytest.mark.skipif(
    not _netns_available(), reason="needs `unshare -n` (root or user namespaces) and iproute2"
)
def test_node_watchdog_when_the_service_is_killed(tmp_path: Path) -> None:
    """SIGKILL of `ehfdi service` while a real-time node runs: the node's watchdog centres
    the spool (the 10 ms timing itself: tests/ehfdi/test_bus_faults.py, in simulated time)."""
    proc = _in_netns(KILL_SCRIPT, tmp_path, 180)
    out = proc.stdout
    assert "service=137" in out and "node=0" in out, out + proc.stderr
    assert "watchdog: no valid command for 10.0 ms, spool to centre" in out, out
    node = re.search(r"commands_ok=(\d+) watchdog_trips=(\d+)", out)
    assert node is not None and int(node[1]) > 100 and int(node[2]) >= 1, out


@pytest.mark.slow
@pytest.mark.skipif(
    not _netns_available(), reason="needs `unshare -n` (root or user namespaces) and iproute2"
)
def test_cia408_service_boots_and_cycles_a_valve_in_another_process(tmp_path: Path) -> None:
    """`ehfdi service --profile cia408` boots the simulated valve of another process by SDO,
    cycles it by SYNC for 4 s of wall time, records, shuts it down (NMT stop); its log
    replays to MATCH; the healthy valve gets no detection or isolation and raises no EMCY
    (cycles missed on a loaded machine are timing, never a plant fault). A node id nobody answers is
    refused in one line, exit 1."""
    proc = _in_netns(VALVE_408_SCRIPT, tmp_path, 240)
    out = proc.stdout
    assert "service=0" in out and "valve=0" in out, out + proc.stderr
    assert "absent=1" in out and "no boot-up message" in out, out
    service = re.search(r"service: stopped at .* samples=(\d+) timeouts=(\d+)", out)
    assert service is not None and int(service[1]) > 1000, out
    assert not PLANT_DECISION.search(out) and "EMCY none" in out, out
    # the shutdown reached the valve: NMT stop after DISABLED
    assert re.search(r"sim-node: stopped at .* NMT STOPPED, device DISABLED", out), out
    from ehfdi.profiles import replay

    assert replay(tmp_path / "service.mcap").match


@pytest.mark.slow
@pytest.mark.skipif(
    not _netns_available(), reason="needs `unshare -n` (root or user namespaces) and iproute2"
)
def test_two_axes_in_one_service_and_one_sim_node_process(tmp_path: Path) -> None:
    """`ehfdi service --axes` drives the two axes of `ehfdi sim-node --axes 2` in another
    process on one bus: a P1 sensor bias on axis 2 is detected there and nowhere else, every
    command of both axes arrives, and each axis's log replays exactly."""
    proc = _in_netns(AXES_SCRIPT, tmp_path, 240)
    out = proc.stdout
    assert "node=0" in out and "service=0" in out, out + proc.stderr
    assert "axes 1, 2, worst-case load 53.2%" in out, out
    for k in (1, 2):
        node = re.search(rf"sim-node: axis {k}: commands_ok=(\d+) watchdog_trips=(\d+)", out)
        assert node is not None and int(node[1]) >= 4900 and int(node[2]) == 0, out
    decisions = {int(m[1]): int(m[2]) for m in
                 re.finditer(r"service: axis (\d) stopped .* timeouts=0 decisions=(\d+)", out)}
    assert decisions[1] == 0 and decisions[2] >= 1, out
    from ehfdi.profiles import replay

    for k in (1, 2):
        r = replay(tmp_path / f"run.axis{k}.mcap")
        assert r.match, k
        assert bool(r.logged_decisions) == (k == 2)


@pytest.mark.slow
@pytest.mark.skipif(
    not _netns_available(), reason="needs `unshare -n` (root or user namespaces) and iproute2"
)
def test_two_cia408_valves_in_one_service_on_one_sync(tmp_path: Path) -> None:
    """`ehfdi service --axes --cycle-ms 2` boots both valves of `ehfdi sim-node --profile
    cia408 --axes 2` (another process) in turn, cycles both on one SYNC, shuts both down
    (NMT stop), and each axis's log replays exactly; neither healthy valve gets a
    detection or an isolation or raises an EMCY, though the SYNC runs on wall time and
    cycles are missed on a loaded machine (that a fault on one valve leaves the other's
    decisions as they are is tests/ehfdi/test_cia408_axes.py's, in lockstep). At 1 ms the
    two do not fit the bus: refused, exit 2."""
    proc = _in_netns(VALVES_408_SCRIPT, tmp_path, 300)
    out = proc.stdout
    assert "service=0" in out and "valves=0" in out, out + proc.stderr
    assert "refused=2" in out and "does not fit" in out and "device.cycle_s" in out, out
    assert out.count("service: booting CiA 408 valve 1 ") == 2, out  # and again below
    assert out.count("service: booting CiA 408 valve 2 ") == 1, out
    assert "2 CiA 408 valves on 1 bus(es), SYNC every 2 ms" in out, out
    samples = {int(m[1]): int(m[2]) for m in re.finditer(
        r"service: axis (\d) stopped .* samples=(\d+) timeouts=\d+ decisions=\d+", out)}
    assert samples[1] > 1000 and samples[2] > 1000, out
    assert not PLANT_DECISION.search(out), out
    assert "service: valve 1 state ACTIVE, EMCY none" in out, out
    assert "service: valve 2 state ACTIVE, EMCY none" in out, out
    assert re.search(r"sim-node: valve 2: stopped at .* NMT STOPPED, device DISABLED", out), out
    # a valve that does not boot stops the start (exit 1), and the one booted before it
    # is stopped again (NMT stop), not left OPERATIONAL without a SYNC
    assert "absent=1" in out and "node 9: no boot-up message" in out, out
    assert re.search(r"sim-node: valve 1: stopped at .* NMT STOPPED", out), out
    from ehfdi.profiles import replay

    for k in (1, 2):
        assert replay(tmp_path / f"run.axis{k}.mcap").match, k
