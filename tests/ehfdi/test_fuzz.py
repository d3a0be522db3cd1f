"""Bad input never crashes a node nor produces an unsafe command (property-based, plus the
scripted fuzz run of scripts/fuzz_bus.py on a small budget)."""

import importlib.util
import math
import sys

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from support import REPO

from dbc.codec import Codec
from dbc.e2e import DATA_IDS, crc8_autosar_profile2
from dbc.frame import ReceivedFrame
from dbc.messages import (
    ControlWord,
    FaultReaction,
    NodeState,
    NodeStatus,
    RejectCounts,
    Rejected,
    SensorData,
    ValveCommand,
)
from dbc.receiver import Receiver
from service.config import load_service_config
from service.dbc_device import DbcDevice
from service.node import ServiceNode
from service.pipeline import Pipeline
from sim_node.config import NodeConfig
from sim_node.node import SimNode
from sim_node.params import load_plant
from sim_node.simulator import Simulator

CODEC = Codec()
IDS = sorted(m.frame_id for m in CODEC.database.messages)
CFG = load_service_config()

frames = st.lists(st.tuples(
    st.one_of(st.sampled_from(IDS), st.integers(0, 0x7FF), st.integers(0, 0x1FFFFFFF)),
    st.binary(min_size=0, max_size=8), st.booleans(), st.booleans(), st.booleans()),
    min_size=1, max_size=40)


def _valid_sensor(counter: int, x: float, p1: float, p2: float) -> tuple[int, bytes]:
    return CODEC.encode(SensorData(counter % 16, NodeState.ACTIVE, x, p1, p2))


def _safe(frames_out: list[tuple[int, bytes]]) -> None:
    """Every frame the service sends is a valid frame of the contract (a peer's receiver
    accepts it: CRC, length, ranges), and a command is ACTIVE or HOLD (never a control
    word the node would reject)."""
    rx = Receiver(CODEC, {"VALVE_CMD", "SERVICE_STATUS", "FAULT_STATUS", "FAULT_ESTIMATE",
                          "FAULT_CONFIDENCE"},
                  max_delta=15)
    for f in frames_out:
        m = rx.receive(*f)
        assert not isinstance(m, Rejected), m
        if isinstance(m, ValveCommand):
            assert m.control_word in (ControlWord.ACTIVE, ControlWord.HOLD)
            assert math.isfinite(m.spool_setpoint) and -1.0 <= m.spool_setpoint <= 1.0


@pytest.mark.slow
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(junk=frames, values=st.lists(st.tuples(st.floats(-0.12, 0.12), st.floats(0, 1e7),
                                              st.floats(0, 1e7)), min_size=5, max_size=30))
def test_service_survives_any_frames_between_valid_ones(junk, values) -> None:
    """Random ids, lengths, payloads and flags mixed into a valid sensor stream with values
    anywhere in range: handle/tick never raise, every command is finite and in [-1, 1]."""
    node = ServiceNode(Pipeline(CFG), CFG, CODEC, DbcDevice(CODEC, CFG.runtime))
    t = 0.0
    for k, (x, p1, p2) in enumerate(values):
        _safe(node.handle(ReceivedFrame(t, *_valid_sensor(k, x, p1, p2))))
        for arb, data, ext, rtr, err in junk[k::len(values)]:
            _safe(node.handle(ReceivedFrame(t, arb, data, is_extended=ext, is_remote=rtr, is_error=err)))
        _safe(node.tick(t))
        t += 1e-3
    assert node.samples >= 1


@settings(max_examples=100, deadline=None)
@given(counters=st.lists(st.integers(0, 15), min_size=1, max_size=60))
@example(counters=[11, 2, 9, 0, 1])  # found by a CI run: three jumps of 7 advanced 21 periods
def test_service_time_never_runs_backwards_or_jumps_on_bad_counters(counters) -> None:
    """Any sequence of counters (repeats, jumps, old frames) from a lockstep node: the
    sample time only moves forward, by at most max_counter_delta periods per frame."""
    node = ServiceNode(Pipeline(CFG), CFG, CODEC, DbcDevice(CODEC, CFG.runtime))
    step_s = CFG.runtime.max_counter_delta * CFG.runtime.period_s
    last_t, frames_since_step = 0.0, 0
    for k, c in enumerate(counters):
        node.handle(ReceivedFrame(k * 1e-3, *_valid_sensor(c, 0.0, 2e6, 3.3e6)))
        frames_since_step += 1
        assert node.t_s >= last_t
        if k and node.t_s > last_t:
            assert node.t_s - last_t <= frames_since_step * step_s + 1e-9
            last_t, frames_since_step = node.t_s, 0
    assert node.t_s <= (len(counters) - 1) * step_s + 1e-9


@settings(max_examples=100, deadline=None)
@given(steps=st.lists(st.tuples(st.integers(0, 15), st.integers(1, 40)), min_size=1, max_size=60))
def test_realtime_service_time_follows_the_clock_across_counter_jumps(steps) -> None:
    """A real-time node, frames arriving after any gaps (1..40 ms) with any counters: the
    sample time never runs backwards, and a step that the counter does not vouch for (a
    resynchronisation) lies within half the counter's range (8 periods) of the clock's gap."""
    node = ServiceNode(Pipeline(CFG), CFG, CODEC, DbcDevice(CODEC, CFG.runtime))
    node.handle(ReceivedFrame(0.0, *CODEC.encode(NodeStatus(0, NodeState.ACTIVE, FaultReaction.NONE, True,
                                              False, RejectCounts()))))
    period = CFG.runtime.period_s
    t_wall, last_t, last_wall, last_samples = 0.0, 0.0, 0.0, 0
    for c, gap_ms in steps:
        t_wall += gap_ms * 1e-3
        node.tick(t_wall)
        node.handle(ReceivedFrame(t_wall, *_valid_sensor(c, 0.0, 2e6, 3.3e6)))
        assert node.t_s >= last_t
        if node.samples > last_samples:
            advance = round((node.t_s - last_t) / period)
            if last_samples and advance > CFG.runtime.max_counter_delta:
                assert abs(advance - (t_wall - last_wall) / period) <= 8 + 1e-6
            last_t, last_wall, last_samples = node.t_s, t_wall, node.samples


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(junk=frames)
def test_sim_node_survives_any_frames(junk) -> None:
    node = SimNode(Simulator(load_plant(), 1), NodeConfig(), CODEC, lockstep=False,
                   key=bytes(16))
    for arb, data, ext, rtr, err in junk:
        node.handle(arb, data, is_extended=ext, is_remote=rtr, is_error=err)
        node.begin_period()
        u = node.end_period()
        assert math.isfinite(u) and -1.0 <= u <= 1.0
    assert not node.sim.faults.active  # nothing injected without the key


def test_bad_crc_on_a_valid_looking_command_is_not_applied() -> None:
    node = SimNode(Simulator(load_plant(), 1), NodeConfig(), CODEC, lockstep=False)
    arb, data = CODEC.encode(ValveCommand(1, 0, ControlWord.ACTIVE, 0.9))
    bad = bytes([data[0] ^ 0x5A]) + data[1:]
    assert crc8_autosar_profile2(bad, DATA_IDS["VALVE_CMD"][1]) != bad[0]
    node.handle(arb, bad)
    node.begin_period()
    assert node.end_period() == 0.0 and node.receiver.counts.crc == 1


def test_scripted_fuzz_run_small(capsys) -> None:
    """scripts/fuzz_bus.py on 5000 frames: no crash, no unsafe command (exit 0)."""
    spec = importlib.util.spec_from_file_location("fuzz_bus", REPO / "scripts" / "fuzz_bus.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["fuzz_bus"] = mod
    spec.loader.exec_module(mod)
    assert mod.main(["--frames", "5000", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "crashes 0, unsafe commands sent 0, unsafe commands applied 0" in out
