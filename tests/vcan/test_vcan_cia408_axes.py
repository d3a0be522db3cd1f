"""Two CiA 408 valves on vcan0: one ``ehfdi service --axes`` process booting and cycling
both on one SYNC, one ``ehfdi sim-node --profile cia408 --axes 2`` process simulating
them (node ids 1 and 2), on the real SocketCAN stack (docs/multi_axis.md, "CiA 408").

The session (module fixture): ``candump -L``, the valves (real time: each SYNC answered
when it arrives), then the service with an axes file of two CiA 408 axes at the 50 ms
cycle of tests/vcan/test_vcan_cia408.py (the emulated VM is tens of times slower than
the kernel's timers), until the capture holds ``RUN_SYNCS`` SYNCs after both valves had their
first command; SIGINT to the service,
the valves and candump. What is tested is the protocol of several valves on the kernel's
stack: each boot by SDO in turn (the synchronous window 0x1007 written), one SYNC
producer for both, each valve's PDOs on its own identifiers, each axis's own log. Not the
decisions: at 50 ms the axis is not controlled in any useful sense (one valve alone makes
decisions there too); that a fault on one CiA 408 axis leaves the other's decisions alone
is tested on the virtual bus (tests/ehfdi/test_cia408_axes.py).
"""

import re
import statistics
import time
from collections.abc import Iterator
from itertools import pairwise

import pytest

from vcan.session import CLI, STARTUP_S, Capture, Frame, Session
from vcan.test_vcan_cia408 import CYCLE_S, _write_config, _write_node_config

NODES = (1, 2)
SYNC, NMT = 0x080, 0x000
RUN_SYNCS = 200


def _cycled(capture: Capture) -> tuple[list[Frame], list[Frame]]:
    """The SYNCs (the first ``RUN_SYNCS``) and every frame from the moment both valves had
    their first command to the last of those SYNCs. Counted from there, not from the first
    SYNC: in the emulated VM the service's first samples take seconds (each numba kernel
    loaded from its cache at its first call), a start-up of the VM's, not the protocol."""
    firsts = [next((k for k, f in enumerate(capture.frames) if f.can_id == 0x200 + n), None)
              for n in NODES]
    if None in firsts:
        return [], []
    window = capture.frames[max(k for k in firsts if k is not None):]
    syncs = [f for f in window if f.can_id == SYNC][:RUN_SYNCS]
    if len(syncs) == RUN_SYNCS:
        window = window[:window.index(syncs[-1]) + 1]
    return syncs, window


@pytest.fixture(scope="module")
def axes408(channel: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Session]:
    d = tmp_path_factory.mktemp("vcan408_axes")
    s = Session(d, Capture(d / "candump.log"))
    _write_config(d)  # d/service.yaml: the CiA 408 device at 50 ms, relaxed timeouts
    axes = d / "axes.yaml"
    axes.write_text("base: service.yaml\naxes:\n"
                    + "".join(f"  - {{node_id: {n}, device: {{profile: cia408}}}}\n"
                              for n in NODES))
    bus = ["-i", "socketcan", "-c", channel]
    try:
        candump = s.start("candump", ["stdbuf", "-oL", "candump", "-L", channel], s.capture.path)
        valves = s.start("valves", [*CLI, "-v", "sim-node", "--profile", "cia408", "--axes",
                                    str(len(NODES)), "--scenario", "healthy", "--config",
                                    str(_write_node_config(d)), *bus])
        s.wait_for("valves start", lambda: "CiA 408 valve" in valves.stderr(),
                   [valves, candump], STARTUP_S)
        service = s.start("service", [*CLI, "service", "--axes", str(axes), "--record",
                                      str(d / "svc.mcap"), *bus])
        running = [valves, service, candump]
        s.wait_for("the SYNC", lambda: "SYNC every" in service.stderr(), running, STARTUP_S)
        s.wait_for(f"{RUN_SYNCS} SYNCs with both valves cycled",
                   lambda: len(_cycled(s.capture)[0]) >= RUN_SYNCS, running)
        s.stop(service)
        s.stop(valves)
        time.sleep(0.5)
        s.stop(candump)
        s.capture.poll()
        yield s
    finally:
        s.kill_remaining()


def test_each_valve_boots_in_turn_with_its_synchronous_window(axes408: Session) -> None:
    """Valve 1's boot (reset, SDO download, NMT start) ends before valve 2's begins; each
    download writes 0x1007 = half the 50 ms cycle (25 000 us) to that valve only; the SYNC
    starts after both are up."""
    s = axes408
    assert s.rc == {"service": 0, "valves": 0, "candump": 0}, s.report()
    window = bytes([0x23, 0x07, 0x10, 0x00]) + round(CYCLE_S / 2 * 1e6).to_bytes(4, "little")
    end = 0
    for n in NODES:
        reset = s.capture.index(NMT, bytes([0x81, n]), end)
        start = s.capture.index(NMT, bytes([0x01, n]), reset)
        requests = [f for f in s.capture.frames[reset:start] if f.can_id == 0x600 + n]
        answers = [f for f in s.capture.frames[reset:start] if f.can_id == 0x580 + n]
        assert len(requests) == len(answers) >= 20, (n, len(requests), len(answers))
        assert not [a for a in answers if a.data[0] == 0x80], f"an SDO abort from valve {n}"
        assert window in [f.data for f in requests], n
        others = [f for f in s.capture.frames[reset:start]
                  if 0x600 < f.can_id < 0x680 and f.can_id != 0x600 + n]
        assert not others, f"SDO to another valve during valve {n}'s boot"
        end = start
    assert not [f for f in s.capture.frames[:end] if f.can_id == SYNC]


def test_one_sync_cycles_both_valves_on_their_own_identifiers(axes408: Session) -> None:
    """One SYNC producer at the cycle (two would halve the period); both valves answer
    with their TPDOs (0x180 / 0x280 + node id) and the service commands each on its RPDO
    (0x200 + node id); neither valve raised an EMCY; each axis logged its own frames."""
    s = axes408
    syncs, window = _cycled(s.capture)
    assert len(syncs) == RUN_SYNCS
    stamps = [float(f.line[1:f.line.index(")")]) for f in syncs[20:]]
    period = statistics.median(b - a for a, b in pairwise(stamps))
    assert period == pytest.approx(CYCLE_S, rel=0.2), period
    counters = [f.data[0] for f in syncs]
    assert all(b == a % 16 + 1 for a, b in pairwise(counters))  # one counter: one producer
    for n in NODES:
        for base in (0x180, 0x280, 0x200):
            assert any(f.can_id == base + n for f in window), (n, hex(base + n), s.report())
        emcy = s.capture.of(0x080 + n)
        if emcy:
            i = s.capture.frames.index(emcy[0])
            around = "\n".join(f.line for f in s.capture.frames[max(0, i - 40):i + 5])
            raise AssertionError(f"EMCY from valve {n}:\n{around}\n{s.report()}")
    err = s.procs["service"].stderr()
    for n in NODES:
        assert re.search(rf"service: valve {n} state \w+, EMCY none", err), s.report()
        m = re.search(rf"service: axis {n} stopped .* samples=(\d+)", err)
        assert m is not None and int(m[1]) > 0, s.report()
    for n in NODES:
        from service.recording import schemas
        from service.recording.reader import read_log

        log = read_log(s.dir / f"svc.axis{n}.mcap", {schemas.TOPIC_RX})
        assert log.recovery.complete and len(log.messages(schemas.TOPIC_RX)) > RUN_SYNCS, n


@pytest.mark.xfail(strict=False, reason=(
    "an open defect or limit: in the emulated VM the service falls behind the two valves' "
    "cycles (its clock advanced 4.65 s in the 13.3 s of 259 SYNCs; 63 commands to valve 1 "
    "in 200 SYNCs with the tick spacing, 64-69 before it), though both valves answer "
    "every SYNC; not reproduced on the host"))
def test_the_service_answers_most_cycles_of_both_valves(axes408: Session) -> None:
    """Each valve's TPDOs and the service's RPDO in more than half of the cycles (in the
    emulated VM a tick of both recorded axes outlasts the 1 ms tick interval: the runtime
    spaces its ticks so that the frames keep most of the loop, docs/cia408.md, "A CPU too
    slow for the tick")."""
    s = axes408
    _, window = _cycled(s.capture)
    for n in NODES:
        for base in (0x180, 0x280, 0x200):
            count = sum(1 for f in window if f.can_id == base + n)
            assert count > RUN_SYNCS // 2, (n, hex(base + n), count, s.report())
        m = re.search(rf"service: axis {n} stopped .* samples=(\d+)", s.procs["service"].stderr())
        assert m is not None and int(m[1]) > RUN_SYNCS // 2, s.report()
