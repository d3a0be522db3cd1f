"""The wiring of one simulated axis and the service that drives it, written once: the
simulator from a scenario (its plant overrides, seed and fault schedule), the sim node
around it, and the service's config with the scenario's trajectory, its pipeline and its
node. The demo, the frame-by-frame loop, the in-process closed loop and the benchmarks
build their runs from here."""

import dataclasses
from dataclasses import dataclass
from typing import Literal

from dbc.codec import Codec
from ehfdi.profiles import get_profile
from ehfdi.scenario import Scenario
from service.config import ServiceConfig, load_service_config
from service.dbc_device import DbcDevice
from service.node import ServiceNode
from service.pipeline import Pipeline
from service.trajectory import Trajectory
from sim_node.config import MachineConfig, NodeConfig, TimingConfig, load_sim_node_config
from sim_node.machine import MachineStandIn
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
    machine_cfg: MachineConfig = dataclasses.field(default_factory=MachineConfig)
    """The machine's controller the sim node stands in for (``config/sim_node.yaml``)."""

    @property
    def periods(self) -> int:
        """Control periods in the scenario's duration."""
        return round(self.scenario.duration_s / self.sim.period_s)

    def sim_node(self, *, lockstep: bool, key: bytes | None = None) -> SimNode:
        """The simulated valve node around the simulator (``key``: its FAULT_INJECT key)."""
        return SimNode(self.sim, self.node_cfg, self.codec, lockstep=lockstep, key=key,
                       machine=self.machine_cfg)

    def machine(self) -> MachineStandIn:
        """The machine's controller on its own (a profile whose simulated device is not the
        DBC node: the CiA 408 valve)."""
        return MachineStandIn(self.codec, self.machine_cfg)

    def pipeline(self) -> Pipeline:
        return Pipeline(self.service_cfg)

    def service_node(self) -> ServiceNode:
        """The service node of a DBC-profile axis (a profile with a boot builds its port
        from the boot: ``DeviceProfile.demo_side``)."""
        return ServiceNode(self.pipeline(), self.service_cfg, self.codec,
                           DbcDevice(self.codec, self.service_cfg.runtime))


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
    get_profile(cfg.device.profile).check_periods(cfg, sim.period_s)
    node = node_cfg.node if scenario.supply_sensor else dataclasses.replace(node_cfg.node,
                                                                             supply_period_s=0.0)
    if scenario.reference_mark_m is not None:
        # the axis has a mark: the node reports it, and the service is configured with its
        # position as a user would enter it (accommodation.reference_mark_m)
        node = dataclasses.replace(node, reference_mark_m=scenario.reference_mark_m)
        cfg = dataclasses.replace(cfg, accommodation=dataclasses.replace(
            cfg.accommodation, reference_mark_m=scenario.reference_mark_m))
    return Axis(scenario, sim, cfg, node, node_cfg.timing, axis_codec(cfg),
                Trajectory(scenario.trajectory), node_cfg.machine)


def axis_codec(cfg: ServiceConfig, *, one_of_several: bool = False) -> Codec:
    """The DBC codec of the axis's service, as its device profile gives it (the DBC
    profile: the ids follow ``device.node_id``; CiA 408: the contract's, except
    ``one_of_several`` valves on one service). ConfigError for a node id outside 1..15
    where the ids follow it."""
    return get_profile(cfg.device.profile).codec(cfg, one_of_several=one_of_several)
