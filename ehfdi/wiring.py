"""The wiring of one simulated axis and the service that drives it, written once: the
simulator from a scenario (its plant overrides, seed and fault schedule), the sim node
around it, and the service's config with the scenario's trajectory, its pipeline and its
node. The demo, the frame-by-frame loop, the in-process closed loop and the benchmarks
build their runs from here."""

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

from dbc.codec import Codec
from dbc.config_io import ConfigError
from ehfdi.scenario import Scenario
from service.config import ServiceConfig, load_service_config
from service.node import ServiceNode
from service.pipeline import Pipeline
from service.trajectory import Trajectory
from sim_node.config import NodeConfig, TimingConfig, load_sim_node_config
from sim_node.node import SimNode
from sim_node.params import PlantConfig, load_plant
from sim_node.simulator import Simulator


@dataclass
class Axis:
    """A scenario's simulated axis and the service's config for it."""

    scenario: Scenario
    sim: Simulator
    service_cfg: ServiceConfig
    """The service config with the scenario's trajectory (and the controller asked for)."""
    node_cfg: NodeConfig
    timing: TimingConfig
    """The node's timing settings (``config/sim_node.yaml``)."""
    codec: Codec
    trajectory: Trajectory
    """The reference the service follows, to measure the true tracking error against."""

    @property
    def periods(self) -> int:
        """Control periods in the scenario's duration."""
        return round(self.scenario.duration_s / self.sim.period_s)

    def sim_node(self, *, lockstep: bool, key: bytes | None = None) -> SimNode:
        """The simulated valve node around the simulator (``key``: its FAULT_INJECT key)."""
        return SimNode(self.sim, self.node_cfg, self.codec, lockstep=lockstep, key=key)

    def pipeline(self) -> Pipeline:
        return Pipeline(self.service_cfg)

    def service_node(self) -> ServiceNode:
        return ServiceNode(self.pipeline(), self.service_cfg, self.codec)


def build_axis(scenario: Scenario, *, service: ServiceConfig | None = None,
               controller: Literal["arc", "pid"] | None = None,
               plant: PlantConfig | None = None) -> Axis:
    """The axis of ``scenario``: ``service`` the service config (default
    ``config/service.yaml``), its trajectory replaced by the scenario's; ``controller``
    overrides its controller; ``plant`` the simulator's base truth (default the node's
    ``config/plant.yaml``). Raises ConfigError when the two periods differ."""
    node_cfg, plant_path = load_sim_node_config()
    base = plant if plant is not None else load_plant(plant_path)
    sim = Simulator(base.with_overrides(scenario.plant), scenario.seed, scenario.schedule())
    cfg = service if service is not None else load_service_config()
    cfg = dataclasses.replace(cfg, trajectory=scenario.trajectory)
    if controller is not None:
        cfg = dataclasses.replace(cfg, controller=controller)
    if cfg.device.profile == "cia408":  # sampled once per SYNC cycle of the valve
        n = cfg.runtime.period_s / sim.period_s
        if not (round(n) >= 1 and math.isclose(n, round(n))):
            raise ConfigError("service config", "runtime.period_s",
                              f"{cfg.runtime.period_s} s is not a whole number of the node's "
                              f"{sim.period_s} s periods")
    elif not math.isclose(cfg.runtime.period_s, sim.period_s):
        raise ConfigError("service config", "runtime.period_s",
                          f"{cfg.runtime.period_s} s differs from the node's {sim.period_s} s")
    node = node_cfg.node if scenario.supply_sensor else dataclasses.replace(node_cfg.node,
                                                                             supply_period_s=0.0)
    if scenario.reference_mark_m is not None:
        # the axis has a mark: the node reports it, and the service is configured with its
        # position as a user would enter it (accommodation.reference_mark_m)
        node = dataclasses.replace(node, reference_mark_m=scenario.reference_mark_m)
        cfg = dataclasses.replace(cfg, accommodation=dataclasses.replace(
            cfg.accommodation, reference_mark_m=scenario.reference_mark_m))
    return Axis(scenario, sim, cfg, node, node_cfg.timing, axis_codec(cfg),
                Trajectory(scenario.trajectory))


def axis_codec(cfg: ServiceConfig, *, one_of_several: bool = False) -> Codec:
    """The DBC codec of the axis: its ids follow ``device.node_id`` in the DBC profile
    (``dbc.database.node_database``); a CiA 408 axis uses the contract's (only the service's
    own status frames are DBC messages there), except ``one_of_several`` valves on one
    service, whose status frames follow their node ids too. ConfigError for a node id
    outside 1..15 where the ids follow it."""
    if cfg.device.profile != "dbc" and not one_of_several:
        return Codec()
    try:
        return Codec.for_node(cfg.device.node_id)
    except ValueError as exc:
        raise ConfigError("service config", "device.node_id", str(exc)) from None
