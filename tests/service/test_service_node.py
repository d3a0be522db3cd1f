"""The service's protocol logic (pure, injected wall times) and its runtime on the virtual bus."""

import dataclasses
import math
import random

import pytest
from support.service_frames import (
    CODEC,
    MS,
    ConstantPipeline,
    SpyPipeline,
    command_of,
    commands_of,
    decode,
    sensor_frame,
    service_node,
    status_of,
)

from dbc.e2e import DATA_IDS, crc8_autosar_profile2
from dbc.frame import ReceivedFrame
from dbc.messages import (
    CommFault,
    ControllerKind,
    ControlWord,
    FaultReaction,
    NodeState,
    NodeStatus,
    RejectCounts,
    ServiceState,
    ServiceStatus,
    ValveCommand,
)
from service.config import ServiceConfig
from service.dbc_device import DbcDevice
from service.node import ServiceNode, safe_command


def test_one_reply_per_valid_sensor_frame_echoes_its_counter(cfg: ServiceConfig) -> None:
    spy = SpyPipeline(cfg)
    node = service_node(cfg, spy)
    assert node.state is ServiceState.INIT
    for k in range(40):
        cmd = command_of(node.handle(ReceivedFrame(k * MS, *sensor_frame(k))))
        assert cmd.sensor_counter == k % 16 and cmd.counter == k % 16
        assert cmd.control_word is ControlWord.ACTIVE and node.last_result is not None
        # the pipeline's own command, clamped, to the setpoint's resolution (1/16384)
        assert cmd.spool_setpoint == pytest.approx(safe_command(node.last_result.command)[0],
                                                   abs=0.5 / 16384 + 1e-12)
    assert node.state is ServiceState.RUNNING and node.comm_fault is CommFault.OK
    assert node.samples == 40 and node.last_result is not None
    assert spy.calls[0] == (0.0, 1) and spy.calls[-1] == pytest.approx((0.039, 1))
    assert node.rejected == RejectCounts()


def test_sample_time_follows_the_counters(cfg: ServiceConfig) -> None:
    spy = SpyPipeline(cfg)
    node = service_node(cfg, spy)
    for c in (0, 1, 3):  # frame 2 lost: accepted with periods = 2
        node.handle(ReceivedFrame(0.0, *sensor_frame(c)))
    assert spy.calls[-1] == pytest.approx((0.003, 2))
    assert node.handle(ReceivedFrame(0.0, *sensor_frame(9))) == []  # jump of 6 > max_counter_delta: rejected
    # a resynchronisation, not 6 periods: no heartbeat seen (a lockstep node), so one
    # period for the rejected frame and one for this one
    node.handle(ReceivedFrame(0.0, *sensor_frame(10)))
    assert spy.calls[-1] == pytest.approx((0.005, 2))
    node.handle(ReceivedFrame(0.0, *sensor_frame(11)))
    assert spy.calls[-1] == pytest.approx((0.006, 1))
    assert node.rejected.counter == 1 and node.samples == 5
    for c in range(12, 40):  # across the 15 -> 0 wrap
        node.handle(ReceivedFrame(0.0, *sensor_frame(c)))
    assert node.t_s == pytest.approx(0.034)


def _heartbeat(node: ServiceNode, t_wall_s: float, *, lockstep: bool) -> None:
    node.handle(ReceivedFrame(t_wall_s, *CODEC.encode(NodeStatus(0, NodeState.ACTIVE, FaultReaction.NONE,
                                                   True, lockstep, RejectCounts()))))


@pytest.mark.parametrize(("arrival_s", "expected_s"),
                         [(0.010, 0.010),   # 6 frames lost, then 9 and 10 on time: 7 periods
                          (0.005, 0.010),   # the clock says 2 periods, the counter's phase 7
                          (0.0165, 0.010)])  # arrivals 4.5 periods late: the phase still wins
def test_counter_jump_resynchronises_on_the_clock_for_a_realtime_node(
        cfg: ServiceConfig, arrival_s: float, expected_s: float) -> None:
    """Real-time node: after a rejected jump, the next accepted frame's time is the clock's
    gap since the last stepped frame, in the counter's phase (the count congruent to the
    counter difference mod 16 nearest to the clock's count)."""
    spy = SpyPipeline(cfg)
    node = service_node(cfg, spy)
    _heartbeat(node, 0.0, lockstep=False)
    for c in (0, 1, 2, 3):
        node.handle(ReceivedFrame(c * MS, *sensor_frame(c)))
    assert node.handle(ReceivedFrame(arrival_s - MS, *sensor_frame(9))) == []  # jump of 6: rejected
    node.handle(ReceivedFrame(arrival_s, *sensor_frame(10)))
    assert spy.calls[-1] == pytest.approx((expected_s, 7))


def test_counter_jumps_in_a_row_advance_one_period_per_frame_in_lockstep(
        cfg: ServiceConfig) -> None:
    """The failing example of the property test below (counters 11, 2, 9, 0, 1: three
    jumps of 7): the old code advanced 7 periods per jump (22 in all); a lockstep node
    sends one frame per period, so it is 4."""
    spy = SpyPipeline(cfg)
    node = service_node(cfg, spy)
    _heartbeat(node, 0.0, lockstep=True)
    for k, c in enumerate((11, 2, 9, 0, 1)):
        node.handle(ReceivedFrame(k * MS, *sensor_frame(c)))
    assert node.rejected.counter == 3 and node.samples == 2
    assert spy.calls[-1] == pytest.approx((0.004, 4))


def test_bad_frames_are_counted_and_reported(cfg: ServiceConfig) -> None:
    node = service_node(cfg)
    fid, data = sensor_frame(0)
    assert node.handle(ReceivedFrame(0.0, fid, bytes([data[0] ^ 0xFF]) + data[1:])) == []  # CRC
    assert node.handle(ReceivedFrame(0.0, fid, data[:5])) == []  # length
    assert node.handle(ReceivedFrame(0.0, 0x123, b"\x00" * 8)) == []  # unknown id
    assert node.handle(ReceivedFrame(0.0, 0x181, data, is_extended=True)) == []  # 29-bit id
    assert node.handle(ReceivedFrame(0.0, fid, data, is_remote=True)) == []
    # position count 0x7FFFF um, beyond the DBC range of +-0.12 m, with a valid CRC
    raw = bytearray(data)
    raw[2], raw[3], raw[4] = 0xFF, 0xFF, (raw[4] & 0xF0) | 0x07
    raw[0] = crc8_autosar_profile2(raw, DATA_IDS["SENSOR_DATA"][raw[1] & 0x0F])
    assert node.handle(ReceivedFrame(0.0, fid, bytes(raw))) == []  # range
    assert len(commands_of(node.handle(ReceivedFrame(0.0, fid, data)))) == 1
    assert node.handle(ReceivedFrame(0.0, fid, data)) == []  # repeated counter
    # known messages not for the service: ignored, not counted
    for name in ("SERVICE_STATUS", "VALVE_CMD", "FAULT_INJECT", "FAULT_INJECT_ACK",
                 "FAULT_STATUS", "FAULT_ESTIMATE"):
        assert node.handle(ReceivedFrame(0.0, CODEC.frame_id(name), b"\x00" * 8)) == []
    # the node's heartbeat is for the service (lockstep flag): a garbage one is a CRC error
    assert node.handle(ReceivedFrame(0.0, CODEC.frame_id("NODE_STATUS"), b"\x00" * 8)) == []
    assert node.device.node_status is None
    c = node.rejected
    assert (c.crc, c.length, c.range, c.counter, c.other) == (2, 1, 1, 1, 3)
    assert node.samples == 1
    status = status_of(node.tick(0.0))
    assert status.rejected == c and status.controller is ControllerKind.ARC
    assert status.state is ServiceState.RUNNING


def test_status_heartbeat_period_and_controller_kind(cfg: ServiceConfig) -> None:
    pid = dataclasses.replace(cfg, controller="pid")
    node = service_node(pid)
    times = [k * MS for k in range(0, 201)]
    sent = [t for t in times if node.tick(t)]
    assert sent == pytest.approx([0.0, 0.05, 0.10, 0.15, 0.20])
    status = status_of(node.tick(0.25))
    assert status.state is ServiceState.INIT and status.controller is ControllerKind.PID
    assert status.comm_fault is CommFault.OK


def test_timeout_safe_state_hold_commands_and_recovery(cfg: ServiceConfig) -> None:
    spy = SpyPipeline(cfg)
    node = service_node(cfg, spy)
    node.tick(0.0)  # heartbeat out of the way
    frames = node.tick(0.5)  # no sensor frame yet: no timeout, only the heartbeat
    assert [f[0] for f in frames] == [CODEC.frame_id("SERVICE_STATUS")]
    assert node.state is ServiceState.INIT
    t = 1.0
    for k in range(10):
        node.handle(ReceivedFrame(t + k * MS, *sensor_frame(k)))
        assert not [f for f in node.tick(t + k * MS) if f[0] != CODEC.frame_id("SERVICE_STATUS")]
    last = t + 9 * MS
    assert [f for f in node.tick(last + 0.005) if f[0] == CODEC.frame_id("VALVE_CMD")] == []
    frames = node.tick(last + 0.0051)  # 5 ms without a valid sensor frame
    hold = command_of([f for f in frames if f[0] == CODEC.frame_id("VALVE_CMD")])
    assert hold.control_word is ControlWord.HOLD and hold.spool_setpoint == 0.0
    assert hold.sensor_counter == 9
    assert node.state is ServiceState.SAFE_STATE and node.comm_fault is CommFault.TIMEOUT
    assert node.timeouts == 1 and spy.resets == 1
    # HOLD repeated every safe_command_period_s, status says SAFE_STATE / TIMEOUT
    period = cfg.runtime.safe_command_period_s
    holds = []
    statuses = []
    for i in range(1, 101):
        for f in node.tick(last + 0.0051 + i * MS):
            msg = decode(f)
            if isinstance(msg, ValveCommand):
                holds.append(msg)
            elif isinstance(msg, ServiceStatus):
                statuses.append(msg)
    assert len(holds) == round(0.1 / period)
    assert all(h.control_word is ControlWord.HOLD and h.spool_setpoint == 0.0 for h in holds)
    assert statuses and all(s.state is ServiceState.SAFE_STATE for s in statuses)
    assert all(s.comm_fault is CommFault.TIMEOUT for s in statuses)
    assert node.timeouts == 1
    # frames return with any counter (the counter check restarted): running again. No
    # heartbeat seen (as from a lockstep node): one period after the last sample
    t2 = last + 0.2
    cmd = command_of(node.handle(ReceivedFrame(t2, *sensor_frame(3))))
    assert cmd.control_word is ControlWord.ACTIVE and cmd.sensor_counter == 3
    assert node.state is ServiceState.RUNNING and node.comm_fault is CommFault.OK
    assert spy.calls[-1] == pytest.approx((0.010, 1))
    assert node.rejected == RejectCounts()
    node.handle(ReceivedFrame(t2 + MS, *sensor_frame(4)))
    assert spy.calls[-1] == pytest.approx((0.011, 1))
    frames = node.tick(t2 + MS + 0.004)  # no timeout yet
    assert CODEC.frame_id("VALVE_CMD") not in [f[0] for f in frames]
    status = status_of([node.status_frame()])
    assert status.state is ServiceState.RUNNING and status.comm_fault is CommFault.OK


@pytest.mark.parametrize(("lockstep", "counter", "expected_s"),
                         [(False, 1, 0.209), (False, 3, 0.211), (True, 1, 0.010)])
def test_time_after_an_outage_follows_a_realtime_node(cfg: ServiceConfig, lockstep: bool,
                                                      counter: int, expected_s: float) -> None:
    """A real-time node (NODE_STATUS.Lockstep = 0) ran on during a 200 ms outage: the
    service's sample time moves on by the clock's gap in the counter's phase (counter 1
    = (9 + 200) mod 16; counter 3 -> the nearest count = 3 - 9 (mod 16), 202), so the
    trajectory stays aligned. A lockstep node advanced one period per frame."""
    spy = SpyPipeline(cfg)
    node = ServiceNode(spy, cfg, CODEC, DbcDevice(CODEC, cfg.runtime))
    node.handle(ReceivedFrame(0.999, *CODEC.encode(NodeStatus(0, NodeState.ACTIVE, FaultReaction.NONE,
                                                True, lockstep, RejectCounts()))))
    for k in range(10):
        node.handle(ReceivedFrame(1.0 + k * MS, *sensor_frame(k)))
        node.tick(1.0 + k * MS)
    node.tick(1.009 + 0.0051)
    assert node.state is ServiceState.SAFE_STATE
    node.handle(ReceivedFrame(1.009 + 0.2, *sensor_frame(counter)))
    assert node.state is ServiceState.RUNNING
    assert spy.calls[-1] == pytest.approx((expected_s, 1))


def test_lost_frames_flag_degraded_for_the_hold_time(cfg: ServiceConfig) -> None:
    node = service_node(cfg)
    hold = cfg.runtime.degraded_hold_s
    node.handle(ReceivedFrame(0.0, *sensor_frame(0)))
    node.handle(ReceivedFrame(0.001, *sensor_frame(1)))
    assert node.comm_fault is CommFault.OK
    node.handle(ReceivedFrame(0.003, *sensor_frame(3)))  # one frame lost
    assert node.comm_fault is CommFault.DEGRADED
    assert status_of(node.tick(0.003)).comm_fault is CommFault.DEGRADED
    k, t = 4, 0.004
    while t < 0.003 + hold - 0.002:
        node.handle(ReceivedFrame(t, *sensor_frame(k)))
        node.tick(t)
        k, t = k + 1, t + MS
    assert node.comm_fault is CommFault.DEGRADED
    while t < 0.003 + hold + 0.002:
        node.handle(ReceivedFrame(t, *sensor_frame(k)))
        node.tick(t)
        k, t = k + 1, t + MS
    assert node.comm_fault is CommFault.OK
    assert status_of([node.status_frame()]).comm_fault is CommFault.OK
    # a jump beyond max_counter_delta (rejected) also means lost frames
    assert node.handle(ReceivedFrame(t, *sensor_frame(k + 6))) == []
    assert node.comm_fault is CommFault.DEGRADED
    assert len(commands_of(node.handle(ReceivedFrame(t + MS, *sensor_frame(k + 7))))) == 1
    assert node.comm_fault is CommFault.DEGRADED


@pytest.mark.parametrize("controller", ["arc", "pid"])
def test_command_always_finite_and_in_range(cfg: ServiceConfig, controller: str) -> None:
    """Extreme but valid measurements (end stops, 0 and 10 MPa): the controller's own output
    is finite and saturates inside [-1, 1] by itself (the service's clamp is the second
    line, tested below), it does reach the limits, and it is what is sent."""
    c = dataclasses.replace(cfg, controller=controller)
    node = service_node(c)
    rng = random.Random(7)
    extremes = (-0.12, -0.1, 0.0, 0.1, 0.12)
    saturated = 0
    for k in range(3000):
        if k % 3 == 0:
            x = rng.choice(extremes)
            p1, p2 = rng.choice((0.0, 1.0e7)), rng.choice((0.0, 1.0e7))
        else:
            x, p1, p2 = rng.uniform(-0.12, 0.12), rng.uniform(0, 1e7), rng.uniform(0, 1e7)
        cmd = command_of(node.handle(ReceivedFrame(k * MS, *sensor_frame(k, x, p1, p2))))
        assert node.last_result is not None
        raw = node.last_result.command
        assert math.isfinite(raw) and -1.0 <= raw <= 1.0
        saturated += abs(raw) == 1.0
        assert cmd.spool_setpoint == pytest.approx(raw, abs=0.5 / 16384 + 1e-12)
    assert node.nan_commands == 0
    assert saturated > 0


@pytest.mark.parametrize(("raw", "sent", "counted"), [
    (math.nan, 0.0, 1), (math.inf, 0.0, 1), (-math.inf, 0.0, 1), (7.5, 1.0, 0), (-3.0, -1.0, 0),
    (0.25, 0.25, 0),
])
def test_bad_controller_output_is_made_safe(cfg: ServiceConfig, raw: float, sent: float,
                                            counted: int) -> None:
    node = service_node(cfg, ConstantPipeline(cfg, raw))
    cmd = command_of(node.handle(ReceivedFrame(0.0, *sensor_frame(0))))
    assert cmd.spool_setpoint == sent and node.nan_commands == counted
    assert safe_command(raw) == (sent, bool(counted))


def test_final_frames(cfg: ServiceConfig) -> None:
    node = service_node(cfg)
    node.handle(ReceivedFrame(0.0, *sensor_frame(5)))
    hold_frame, status_frame = node.final_frames()
    hold = decode(hold_frame)
    status = decode(status_frame)
    assert isinstance(hold, ValveCommand) and hold.control_word is ControlWord.HOLD
    assert hold.spool_setpoint == 0.0 and hold.sensor_counter == 5
    assert isinstance(status, ServiceStatus) and status.state is ServiceState.STOPPING


@pytest.mark.parametrize("lockstep", [False, True])
def test_a_late_sample_of_a_realtime_node_is_timing_not_a_fault(cfg: ServiceConfig,
                                                                 lockstep: bool) -> None:
    """A frame arriving 0.7 ms behind the node's phase (its command misses the node's next
    period): DEGRADED communication and the detectors quiet for fdi.decision.late_quiet_s, no
    alarm; jitter below runtime.late_threshold_s is not late; a lockstep node waits for
    the command, so nothing is late there."""
    node = service_node(cfg)
    _heartbeat(node, 0.0, lockstep=lockstep)
    for c in range(1, 9):
        node.handle(ReceivedFrame(c * MS + (0.0002 if c % 3 else 0.0), *sensor_frame(c % 16)))
    assert node.late_samples == 0 and node.comm_fault is CommFault.OK
    node.handle(ReceivedFrame(9 * MS + 0.0007, *sensor_frame(9)))
    monitor = node.pipeline.monitor
    assert monitor is not None
    if lockstep:
        assert node.late_samples == 0 and node.comm_fault is CommFault.OK
        return
    assert node.late_samples == 1 and node.comm_fault is CommFault.DEGRADED
    assert monitor._late_until_s == pytest.approx(node.t_s + cfg.fdi.decision.late_quiet_s)
    quiet = min(d.quiet_until_s for d in monitor.decision.values())
    assert quiet >= node.t_s + cfg.fdi.decision.late_quiet_s - 1e-9  # (here inside the start's quiet)
    assert not node.pipeline.monitor.alarmed
