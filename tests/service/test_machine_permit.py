"""The machine's permission for the active tests on the service side: MACHINE_STATUS through
either device port (E2E checked, its rejections counted), the node's
``Pipeline.test_permitted`` with the timeout, and the fault frames that carry the test's
state, kind and the confidence (FAULT_STATUS on a change of the test's state)."""

import dataclasses

import pytest
from support.codec_cases import dbc_text_before_the_tests
from support.service_frames import CODEC, MS, sensor_frame, service_node

from dbc.codec import Codec
from dbc.frame import ReceivedFrame
from dbc.messages import (
    DetectedClass,
    FaultConfidence,
    FaultEstimate,
    FaultStatus,
    IsolatedFault,
    MachineStatus,
    RejectCounts,
    StandstillTest,
    TestState,
)
from service.cia408_boot import LinkedNetwork, boot_valve
from service.cia408_device import CiA408Device
from service.config import DeviceConfig, ServiceConfig
from service.dbc_device import DbcDevice
from service.device import Measurement
from service.fdi.decision import FdiStatus
from service.node import ServiceNode
from service.pipeline import Pipeline, StepResult
from sim_node.cia408_valve import CiA408Valve
from sim_node.params import PlantConfig
from sim_node.simulator import Simulator

MACHINE_ID = CODEC.frame_id("MACHINE_STATUS")


def permit(counter: int, granted: bool = True) -> tuple[int, bytes]:
    return CODEC.encode(MachineStatus(counter % 16, granted))


def test_the_dbc_port_decodes_the_permission_and_counts_a_rejected_frame(
        cfg: ServiceConfig) -> None:
    dev = DbcDevice(CODEC, cfg.runtime)
    assert MACHINE_ID in dev.frame_ids()
    assert dev.receive(ReceivedFrame(0.0, *permit(0))).test_permit is True  # type: ignore[union-attr]
    assert dev.receive(ReceivedFrame(0.01, *permit(1, False))).test_permit is False  # type: ignore[union-attr]
    frame_id, data = permit(2)
    bad = dev.receive(ReceivedFrame(0.02, frame_id, bytes([data[0] ^ 1, data[1]])))
    assert bad is not None and bad.test_permit is False and bad.sample is None
    again = dev.receive(ReceivedFrame(0.03, *permit(2)))  # the counter after the bad frame
    assert again is not None and again.test_permit is True
    assert dev.rejected == RejectCounts(crc=1)


def test_the_node_holds_the_permission_until_its_timeout(cfg: ServiceConfig) -> None:
    node = service_node(cfg)
    pipeline = node.pipeline
    assert cfg.runtime.test_permit_timeout_s == 0.05 and not pipeline.test_permitted
    assert node.handle(ReceivedFrame(0.0, *permit(0))) == []
    assert pipeline.test_permitted and node.permit.granted
    node.tick(0.049)
    assert pipeline.test_permitted
    node.handle(ReceivedFrame(0.05, *sensor_frame(0)))
    assert pipeline.test_permitted
    node.tick(0.0505)
    assert not pipeline.test_permitted  # 50 ms without a frame
    # after the silence any counter is taken (the counter check restarted)
    node.handle(ReceivedFrame(0.2, *permit(9)))
    assert pipeline.test_permitted
    node.handle(ReceivedFrame(0.21, *permit(10, False)))
    assert not pipeline.test_permitted
    node.handle(ReceivedFrame(0.22, *permit(11)))
    assert pipeline.test_permitted
    node.handle(ReceivedFrame(0.23, *permit(11)))  # repeated counter: rejected, withdrawn
    assert not pipeline.test_permitted and node.rejected.counter == 1


def test_a_sample_is_stepped_with_the_permission_of_its_time(cfg: ServiceConfig) -> None:
    """The timeout is applied before the pipeline's step, not only at the next tick."""
    seen: list[bool] = []

    class Spy(Pipeline):
        def step(self, t_s: float, m: Measurement, periods: int = 1, node_active: bool = True,
                 spool: float | None = None) -> StepResult:
            seen.append(self.test_permitted)
            return super().step(t_s, m, periods, node_active, spool)

    node = service_node(cfg, Spy(cfg))
    node.handle(ReceivedFrame(0.0, *permit(0)))
    node.handle(ReceivedFrame(0.001, *sensor_frame(0)))
    node.handle(ReceivedFrame(0.08, *sensor_frame(1)))
    assert seen == [True, False]


class ScriptedTests(Pipeline):
    """The real pipeline, with the active test's state, kind and the confidence as a test
    script says (the active tests themselves are another module's)."""

    def __init__(self, cfg: ServiceConfig, script: dict[int, tuple[TestState, StandstillTest]]):
        super().__init__(cfg)
        self.script = script
        self.state = TestState.NONE
        self.kind = StandstillTest.NONE

    @property
    def test_kind(self) -> StandstillTest:
        return self.kind

    def step(self, t_s: float, m: Measurement, periods: int = 1, node_active: bool = True,
             spool: float | None = None) -> StepResult:
        res = super().step(t_s, m, periods, node_active, spool)
        if self.samples in self.script:
            self.state, self.kind = self.script[self.samples]
        fault = FdiStatus(True, DetectedClass.LEAKAGE, IsolatedFault.INTERNAL_LEAKAGE, 1e-12,
                          0.0, None, 0.625)
        return res._replace(fault=fault, test_state=self.state)


def _fault_frames(frames: list[tuple[int, bytes]]) -> list[object]:
    return [m for m in (CODEC.decode(*f) for f in frames)
            if isinstance(m, FaultStatus | FaultEstimate | FaultConfidence)]


def test_fault_status_goes_out_at_once_when_the_test_state_changes(cfg: ServiceConfig) -> None:
    script = {10: (TestState.WAITING, StandstillTest.NONE),
              30: (TestState.RUNNING, StandstillTest.NULL_HOLD),
              31: (TestState.RUNNING, StandstillTest.NULL_HOLD),
              60: (TestState.CONFIRMED, StandstillTest.NULL_HOLD)}
    node = service_node(cfg, ScriptedTests(cfg, script))
    sent: dict[int, list[object]] = {}
    for k in range(80):
        got = _fault_frames(node.handle(ReceivedFrame(k * MS, *sensor_frame(k))))
        if got:
            sent[k + 1] = got  # by the pipeline's sample count
    # the first sample (the periodic frames are due), then each change, nothing else
    assert sorted(sent) == [1, 10, 30, 60]
    status, estimate, confidence = sent[30]
    assert isinstance(status, FaultStatus) and status.test_state is TestState.RUNNING
    assert isinstance(estimate, FaultEstimate) and estimate.test_kind is StandstillTest.NULL_HOLD
    assert confidence == FaultConfidence(confidence.counter, IsolatedFault.INTERNAL_LEAKAGE,  # type: ignore[union-attr]
                                         0.625)
    assert sent[60][0].test_state is TestState.CONFIRMED  # type: ignore[union-attr]
    states = [(c.test_state, c.events) for c in node.fault_history]
    assert states[-3:] == [("WAITING", ()), ("RUNNING", ()), ("CONFIRMED", ())]


def test_a_dbc_without_the_new_frames_gets_the_fault_frames_it_had(cfg: ServiceConfig) -> None:
    """A log's DBC from before FAULT_CONFIDENCE: replay must produce the frames it logged."""
    old = Codec.from_dbc_text(dbc_text_before_the_tests())
    node = ServiceNode(Pipeline(cfg), cfg, old, DbcDevice(old, cfg.runtime))
    frames = node.handle(ReceivedFrame(0.0, *sensor_frame(0)))
    assert [old.message_name(f[0]) for f in frames] == ["VALVE_CMD", "FAULT_STATUS",
                                                         "FAULT_ESTIMATE"]
    # and MACHINE_STATUS's id is nobody's: skipped, no permission
    node.handle(ReceivedFrame(0.001, *permit(0)))
    assert not node.pipeline.test_permitted


def test_the_cia408_port_receives_the_machine_s_frame_beside_the_pdos(
        plant: PlantConfig, cfg: ServiceConfig) -> None:
    valve = CiA408Valve(Simulator(plant, 1), 3)
    valve.boot()
    net = LinkedNetwork(lambda cid, data: valve.handle(valve.t_s, cid, data))
    link = boot_valve(net, DeviceConfig(profile="cia408", node_id=3))
    assert MACHINE_ID not in CiA408Device(link).frame_ids()
    cfg408 = dataclasses.replace(cfg, device=DeviceConfig(profile="cia408", node_id=3))
    dev = CiA408Device.from_config(link, cfg408, sync_produced_here=True, codec=CODEC)
    assert MACHINE_ID in dev.frame_ids()
    node = ServiceNode(Pipeline(cfg408), cfg408, CODEC, dev)
    node.handle(ReceivedFrame(0.0, *permit(4)))
    assert node.pipeline.test_permitted
    frame_id, data = permit(5)
    node.handle(ReceivedFrame(0.01, frame_id, data + b"\x00"))  # wrong length: rejected
    assert not node.pipeline.test_permitted and dev.rejected.length == 1
    node.handle(ReceivedFrame(0.02, *permit(6)))
    assert node.pipeline.test_permitted
    node.tick(0.0701)
    assert not node.pipeline.test_permitted


@pytest.mark.parametrize("timeout_s", [0.02, 0.2])
def test_the_timeout_is_the_runtime_s(cfg: ServiceConfig, timeout_s: float) -> None:
    cfg = dataclasses.replace(cfg, runtime=dataclasses.replace(
        cfg.runtime, test_permit_timeout_s=timeout_s))
    node = service_node(cfg)
    node.handle(ReceivedFrame(0.0, *permit(0)))
    node.tick(timeout_s - 0.001)
    assert node.pipeline.test_permitted
    node.tick(timeout_s + 0.001)
    assert not node.pipeline.test_permitted
