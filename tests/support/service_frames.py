"""Shared by the service node and runtime tests: frames built and read with the codec, and
pipelines that record or fake their steps."""

import uuid

from dbc.codec import Codec
from dbc.messages import (
    NodeState,
    SensorData,
    ServiceStatus,
    ValveCommand,
)
from service.config import ServiceConfig
from service.dbc_device import DbcDevice
from service.device import Measurement
from service.node import ServiceNode
from service.pipeline import Pipeline, StepResult

CODEC = Codec()
SENSOR_ID = CODEC.frame_id("SENSOR_DATA")
MS = 1e-3


def new_channel() -> str:
    return f"test-{uuid.uuid4().hex[:8]}"


class SpyPipeline(Pipeline):
    """The real pipeline, recording (t, periods) of every step."""

    def __init__(self, cfg: ServiceConfig) -> None:
        super().__init__(cfg)
        self.calls: list[tuple[float, int]] = []
        self.resets = 0

    def step(self, t_s: float, m: Measurement, periods: int = 1,
             node_active: bool = True, spool: float | None = None) -> StepResult:
        self.calls.append((t_s, periods))
        return super().step(t_s, m, periods, node_active, spool)

    def reset(self) -> None:
        self.resets += 1
        super().reset()


class ConstantPipeline(Pipeline):
    """A broken controller: always the same command."""

    def __init__(self, cfg: ServiceConfig, command: float) -> None:
        super().__init__(cfg)
        self.command = command

    def step(self, t_s: float, m: Measurement, periods: int = 1,
             node_active: bool = True, spool: float | None = None) -> StepResult:
        return StepResult(self.command, 0.0, 0.0)


def sensor_frame(counter: int, position_m: float = 0.0, p1_pa: float = 2.0e6,
            p2_pa: float = 3.3e6) -> tuple[int, bytes]:
    return CODEC.encode(SensorData(counter % 16, NodeState.ACTIVE, position_m, p1_pa, p2_pa))


def decode(frame: tuple[int, bytes]) -> object:
    return CODEC.decode(*frame)


def commands_of(frames: list[tuple[int, bytes]]) -> list[tuple[int, bytes]]:
    """The VALVE_CMD frames of a reply (FAULT_STATUS/FAULT_ESTIMATE may follow when due)."""
    return [f for f in frames if f[0] == CODEC.frame_id("VALVE_CMD")]


def command_of(frames: list[tuple[int, bytes]]) -> ValveCommand:
    (frame,) = commands_of(frames)
    cmd = decode(frame)
    assert isinstance(cmd, ValveCommand)
    return cmd


def status_of(frames: list[tuple[int, bytes]]) -> ServiceStatus:
    statuses = [s for s in map(decode, frames) if isinstance(s, ServiceStatus)]
    assert len(statuses) == 1, frames
    return statuses[0]


def service_node(cfg: ServiceConfig, pipeline: Pipeline | None = None) -> ServiceNode:
    return ServiceNode(pipeline if pipeline is not None else Pipeline(cfg), cfg, CODEC,
                       DbcDevice(CODEC, cfg.runtime))
