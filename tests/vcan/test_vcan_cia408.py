"""The CiA 408 profile on the real SocketCAN stack: the simulated valve and the service as
two OS processes on python-can's ``socketcan`` interface, can-utils beside them.

One session (the module fixture):

1. ``candump -L <channel>``, and ``ehfdi demo`` for 50 ms (the numba cache, as in
   test_vcan.py);
2. ``ehfdi -v sim-node --profile cia408 --node-id 3`` (real time: the plant on its own
   clock, every SYNC answered when it arrives);
3. ``ehfdi service --profile cia408 --node-id 3 --record``: the boot sequence by SDO, then
   the SYNC from python-can's ``send_periodic``, which on SocketCAN is the kernel's
   broadcast manager;
4. once the capture holds ``RUN_SYNCS`` SYNCs (15 s): ``cansend <channel> 000#0203`` (NMT stop to
   node 3): the valve stops its PDOs, the service must take its communication-loss
   reaction (safe state, HOLD);
5. SIGINT to the service (its shutdown: HOLD, DISABLED, SYNC off, NMT stop), the valve,
   candump.

The emulated VM is tens of times slower than the kernel's timers: the configs relax the
wall-time limits (sensor timeout, heartbeats, SDO timeout) and the tests assert the
protocol (order, identifiers, the SYNC's period as the kernel sends it), not the loop's
tracking.
"""

import statistics
import subprocess
import time
from collections.abc import Iterator
from itertools import pairwise
from pathlib import Path

import pytest
import yaml

from service.config import ARSR_MAX_GAIN_TIMES_PERIOD
from vcan.session import CLI, REPO, STARTUP_S, STEP_S, Capture, Session

NODE = 3
SYNC, NMT = 0x080, 0x000
TPDO1, TPDO2, RPDO1 = 0x180 + NODE, 0x280 + NODE, 0x200 + NODE
SDO_RX, SDO_TX, HEARTBEAT = 0x600 + NODE, 0x580 + NODE, 0x700 + NODE
RUN_SYNCS = 300
CYCLE_S = 0.05
"""The SYNC period of this session. The emulated VM runs Python ~30x slower than the host:
at 1 ms neither process keeps up with the kernel's SYNC (measured: the valve answered
SYNCs seconds late, the service got 19 samples), so the session runs a 50 ms cycle, at
which both answer within the cycle. Its axis is not controlled at that cycle in any
useful sense; the tracking of the profile is tested on the virtual bus
(tests/ehfdi/test_cia408_loop.py). What is tested here is the protocol on the kernel's
stack: the boot, the broadcast manager's SYNC, the cycle, NMT stop and its reaction."""


def _write_config(d: Path) -> Path:
    cfg = yaml.safe_load((REPO / "config" / "service.yaml").read_text())
    cfg["runtime"]["sensor_timeout_s"] = 10.0
    # one sample per SYNC: the sample period is the cycle, the reconstructions' gains at
    # the k T of service.config.at_cycle
    cfg["runtime"]["period_s"] = CYCLE_S
    for gain in ("arsr_gain_per_s", "velocity_arsr_gain_per_s"):
        cfg["fdi"]["residuals"][gain] = ARSR_MAX_GAIN_TIMES_PERIOD / CYCLE_S
    # the machine's MACHINE_STATUS once per cycle (_write_node_config): its permission
    # outlives a few cycles' delay of the emulated CPU
    cfg["runtime"]["test_permit_timeout_s"] = 10.0
    dev = cfg["device"]
    dev.update({"profile": "cia408", "node_id": NODE, "cycle_s": CYCLE_S,
                "heartbeat_timeout_s": 30.0, "master_heartbeat_ms": 10000,
                "boot_timeout_s": 300.0, "sdo_timeout_s": 30.0})
    path = d / "service.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def _write_node_config(d: Path) -> Path:
    """The shipped sim node config with the machine's MACHINE_STATUS once per cycle instead
    of every 10 ms: at 10 ms, two valves' machine frames were most of the session's
    frames (16 700 of the first 18 550 captured, while the service started), each one
    read by the valves, candump, the service and its writer on the emulated CPU, which
    then had too little left for the cycle (18 samples of an axis in 190 cycles)."""
    node = yaml.safe_load((REPO / "config" / "sim_node.yaml").read_text())
    node["plant"] = str(REPO / "config" / "plant.yaml")
    node["machine"]["period_s"] = CYCLE_S
    path = d / "sim_node.yaml"
    path.write_text(yaml.safe_dump(node, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def session(channel: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Session]:
    d = tmp_path_factory.mktemp("vcan408")
    s = Session(d, Capture(d / "candump.log"))
    cfg = _write_config(d)
    bus = ["-i", "socketcan", "-c", channel]
    try:
        candump = s.start("candump", ["stdbuf", "-oL", "candump", "-L", channel], s.capture.path)
        warmup = s.start("warm-up", [*CLI, "demo", "--scenario", "healthy", "--duration",
                                     "0.05", "--no-record"])
        valve = s.start("valve", [*CLI, "-v", "sim-node", "--profile", "cia408", "--node-id",
                                  str(NODE), "--scenario", "healthy", "--config",
                                  str(_write_node_config(d)), *bus])
        s.wait_for("valve start", lambda: "CiA 408 valve" in valve.stderr(), [valve, candump],
                   STARTUP_S)
        s.rc["warm-up"] = warmup.popen.wait(timeout=STARTUP_S)
        service = s.start("service", [*CLI, "-v", "service", "--config", str(cfg), "--record",
                                      str(d / "svc.mcap"), *bus])
        running = [valve, service, candump]
        s.wait_for("the SYNC", lambda: "SYNC every" in service.stderr(), running, STARTUP_S)
        s.wait_for(f"{RUN_SYNCS} SYNCs", lambda: len(s.capture.of(SYNC)) >= RUN_SYNCS, running)
        s.cansend = subprocess.run(["cansend", channel, f"000#02{NODE:02X}"],
                                   capture_output=True, text=True, timeout=STEP_S)
        s.wait_for("the service's safe state",
                   lambda: "safe state (HOLD)" in service.stderr(), running)
        time.sleep(1.0)
        s.stop(service)
        s.stop(valve)
        time.sleep(0.5)
        s.stop(candump)
        s.capture.poll()
        yield s
    finally:
        s.kill_remaining()


def test_the_boot_sequence_on_the_bus(session: Session) -> None:
    s = session
    assert s.rc == {"warm-up": 0, "service": 0, "valve": 0, "candump": 0}, s.report()
    reset = s.capture.index(NMT, bytes([0x81, NODE]))
    bootup = s.capture.index(HEARTBEAT, b"\x00", reset)
    first_sdo = s.capture.index(SDO_RX, None, bootup)
    start = s.capture.index(NMT, bytes([0x01, NODE]), first_sdo)
    between = s.capture.frames[first_sdo:start]
    requests = [f for f in between if f.can_id == SDO_RX]
    answers = [f for f in between if f.can_id == SDO_TX]
    assert len(requests) == len(answers) >= 20
    assert requests[0].data[1:4] == bytes([0x00, 0x10, 0x00])  # 0x1000 first
    assert not [a for a in answers if a.data[0] == 0x80], "an SDO abort"
    # no PDO before the NMT start; the SYNC starts after it
    assert not [f for f in s.capture.frames[:start] if f.can_id in (TPDO1, TPDO2, SYNC)]


def test_candump_shows_the_sync_at_the_cycle_time_with_its_counter(session: Session) -> None:
    syncs = session.capture.of(SYNC)
    assert len(syncs) >= RUN_SYNCS
    stamps = [float(f.line[1:f.line.index(")")]) for f in syncs[20:RUN_SYNCS]]
    period = statistics.median(b - a for a, b in pairwise(stamps))
    assert period == pytest.approx(CYCLE_S, rel=0.2), period
    counters = [f.data[0] for f in syncs[:RUN_SYNCS]]
    assert set(counters) == set(range(1, 17))
    assert all(b == a % 16 + 1 for a, b in pairwise(counters))


def test_the_valve_answers_the_syncs_and_the_service_commands_it(session: Session) -> None:
    s = session
    assert len(s.capture.of(TPDO1)) > RUN_SYNCS // 2 and len(s.capture.of(TPDO2)) > RUN_SYNCS // 2
    rpdos = s.capture.of(RPDO1)
    assert len(rpdos) > RUN_SYNCS // 2
    # the walk DISABLED -> HOLD -> ACTIVE in the control words (bits M H D)
    words = [int.from_bytes(f.data[:2], "little") & 0x7 for f in rpdos]
    assert words[0] == 0b011 and 0b111 in words


def test_nmt_stop_from_cansend_gives_the_communication_loss_reaction(session: Session) -> None:
    s = session
    assert s.cansend is not None and s.cansend.returncode == 0, s.cansend
    stop = s.capture.index(NMT, bytes([0x02, NODE]))
    after = s.capture.frames[stop + 1:]
    # the valve stopped: no PDO of it after the command (a frame already queued aside)
    assert len([f for f in after if f.can_id in (TPDO1, TPDO2)]) <= 2
    assert [f.data for f in after if f.can_id == HEARTBEAT][-1:] == [b"\x04"] or not [
        f for f in after if f.can_id == HEARTBEAT]
    err = s.procs["service"].stderr()
    assert "no valid sensor frame" in err and "safe state (HOLD)" in err, s.report()
    assert "service: stopped at" in err
