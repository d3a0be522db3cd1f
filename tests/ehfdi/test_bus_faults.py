"""Faults of the bus between the valve node and the service: lost, delayed and reordered
frames, an outage, send failures, a dead service (docs/bus_faults.md).

The closed loop runs frame by frame (ehfdi/frame_loop.py): both nodes' real protocol
state machines, the service's real pipeline, time from the simulator, the channel deciding
each frame's fate, so every run is exactly repeatable.
"""

import dataclasses

import can
import numpy as np
import pytest

from dbc.codec import Codec
from dbc.messages import CommFault, ControlWord, NodeState, SensorData, ServiceState, ValveCommand
from ehfdi.frame_loop import LoopResult, outage, random_delay, random_loss, run_frame_loop
from ehfdi.scenario import load_scenario
from service.config import load_service_config
from service.dbc_device import DbcDevice
from service.node import ServiceNode
from service.pipeline import Pipeline
from service.runtime import ServiceRuntime

SENSOR = 0x181
DURATION_S = 8.0


@pytest.fixture(scope="module")
def healthy() -> LoopResult:
    return run_frame_loop(dataclasses.replace(load_scenario("healthy"), duration_s=DURATION_S))


def _no_plant_fault(r: LoopResult) -> None:
    f = r.service.last_result.fault if r.service.last_result is not None else None
    assert f is not None and not f.alarm and f.detection_time_s is None, f
    assert r.service.pipeline.accommodating is None


def _commands_safe(r: LoopResult) -> None:
    # the applied commands are decoded frames: finite and in [-1, 1] by the DBC's signal
    # range whatever the service computed (checking that could not fail). What can: the
    # service never replaced a non-finite command, and the node rejected none of its
    # command frames as out of range
    assert r.service.nan_commands == 0
    assert r.node.receiver.counts.range == 0


@pytest.mark.slow
def test_ten_percent_of_sensor_frames_lost(healthy: LoopResult) -> None:
    """The loop keeps tracking, no plant-fault alarm, the service flags DEGRADED."""
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=DURATION_S)
    r = run_frame_loop(sc, to_service=random_loss(0.10, seed=1, ids={SENSOR}))
    sensor_frames = DURATION_S * 1000
    assert 0.08 * sensor_frames < r.to_service.lost < 0.12 * sensor_frames
    # measured RMS from 1 s relative to the healthy run: 1.022 here, 1.020 lost both ways,
    # 1.013 delayed/reordered, 0.86 from 0.5 s after the outage; bounds 1.5x
    assert r.rms(1.0) < 1.5 * healthy.rms(1.0)
    _no_plant_fault(r)
    _commands_safe(r)
    assert r.comm_faults.count("DEGRADED") > 0.9 * len(r.comm_faults)
    assert r.node.watchdog_trips == 0


@pytest.mark.slow
def test_ten_percent_lost_both_ways(healthy: LoopResult) -> None:
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=DURATION_S)
    r = run_frame_loop(sc, to_service=random_loss(0.10, seed=2), to_node=random_loss(0.10, seed=3))
    assert r.rms(1.0) < 1.5 * healthy.rms(1.0)
    _no_plant_fault(r)
    _commands_safe(r)


@pytest.mark.slow
def test_outage_of_100_ms_safe_state_then_recovery(healthy: LoopResult) -> None:
    """Nothing gets through for 100 ms: the service enters its safe state (HOLD) once its
    sensor timeout has passed, the node's watchdog centres the spool, and both resume by
    themselves; tracking is back to normal 0.5 s after the outage, no plant-fault alarm."""
    cfg = load_service_config()
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=DURATION_S)
    start = 4000
    r = run_frame_loop(sc, to_service=outage(start, 100), to_node=outage(start, 100))
    states = r.service_states
    entered = states.index("SAFE_STATE")
    timeout_periods = round(cfg.runtime.sensor_timeout_s / 1e-3)
    assert start + timeout_periods - 1 <= entered <= start + timeout_periods + 1
    assert "SAFE_STATE" not in states[start + 102:]
    assert r.comm_faults[entered] == "TIMEOUT"
    assert r.node.watchdog_trips == 1
    assert np.all(r.command[start + 11:start + 100] == 0.0)  # the node held the spool centred
    assert r.service.timeouts == 1
    back = (start + 100) / 1000 + 0.5
    assert r.rms(back) < 1.5 * healthy.rms(back)
    _no_plant_fault(r)
    _commands_safe(r)


@pytest.mark.slow
def test_delayed_and_reordered_frames(healthy: LoopResult) -> None:
    """5 % of the frames each way late by 1-3 periods (overtaken by later ones): old frames
    are rejected by the counter check (counted), the loop tracks, no plant-fault alarm."""
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=DURATION_S)
    r = run_frame_loop(sc, to_service=random_delay(0.05, 3, seed=4),
                       to_node=random_delay(0.05, 3, seed=5))
    assert r.service.rejected.counter > 100 and r.node.receiver.counts.counter > 100
    assert r.rms(1.0) < 1.5 * healthy.rms(1.0)
    assert r.service.timeouts == 0
    _no_plant_fault(r)
    _commands_safe(r)


def test_node_centres_the_spool_when_the_service_dies() -> None:
    """The service stops answering (dead): within the node's watchdog time the spool goes
    to centre and the node reports FAULT_HOLD."""
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=2.0)
    death = 1500
    r = run_frame_loop(sc, service_alive=lambda k: k < death)
    assert r.command[death - 1] != 0.0
    watchdog_periods = 10
    assert np.all(r.command[death + watchdog_periods:] == 0.0)
    assert r.node.watchdog_trips == 1 and r.node.state is NodeState.FAULT_HOLD


class _FailingBus(can.BusABC):
    """A bus whose sends fail (python-can's error for a bus-off controller / full queue)
    while ``failing`` is set; receives from a virtual channel."""

    def __init__(self, channel: str) -> None:
        self._inner = can.Bus(interface="virtual", channel=channel)
        self.failing = True
        self.attempts = 0
        super().__init__(channel=channel)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.attempts += 1
        if self.failing:
            raise can.CanOperationError("Transmit buffer full (bus off)")
        self._inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self._inner.recv(timeout), False

    def shutdown(self) -> None:
        self._inner.shutdown()
        super().shutdown()


def test_send_failures_are_counted_never_raised_and_the_loop_resumes(
        caplog: pytest.LogCaptureFixture) -> None:
    cfg = load_service_config()
    codec = Codec()
    channel = "bus-off-test"
    node = ServiceNode(Pipeline(cfg), cfg, codec, DbcDevice(codec, cfg.runtime))

    clock = iter(np.arange(0.0, 10.0, 1e-3))
    with _FailingBus(channel) as bus, can.Bus(interface="virtual", channel=channel) as peer:
        srt = ServiceRuntime(bus, node, clock=lambda: float(next(clock)))
        for k in range(20):  # bus off: every send fails, nothing escapes
            arb, data = codec.encode(SensorData(k % 16, NodeState.ACTIVE, 0.0, 2e6, 3.3e6))
            peer.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
            srt.poll(0.01)
        assert srt.stats.send_errors >= 20 and srt.stats.frames_sent == 0
        assert node.samples == 20
        failed = [r for r in caplog.records if "failed" in r.getMessage()]
        assert 1 <= len(failed) <= 2  # rate-limited: not one line per failed frame
        bus.failing = False  # the controller recovered: the next period's frames go out
        arb, data = codec.encode(SensorData(20 % 16, NodeState.ACTIVE, 0.0, 2e6, 3.3e6))
        peer.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
        srt.poll(0.01)
        got = [peer.recv(0.1) for _ in range(2)]
        cmds = [codec.decode(m.arbitration_id, bytes(m.data)) for m in got if m is not None]
        cmd = next(c for c in cmds if isinstance(c, ValveCommand))
        assert cmd.control_word is ControlWord.ACTIVE and cmd.sensor_counter == 20 % 16
        assert srt.stats.frames_sent >= 1
        assert node.state is ServiceState.RUNNING and node.comm_fault is CommFault.OK
    assert any("sending works again" in r.getMessage() for r in caplog.records)
