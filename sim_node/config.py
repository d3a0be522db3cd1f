"""``config/sim_node.yaml``: the simulated node's own configuration.

Only dataclasses: importing it does not import the simulator (``ehfdi inject`` reads the
node's bus and injection settings from it).
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from dbc.bus import BusConfig
from dbc.config_io import bounded, from_mapping, load_yaml, repo_config_dir


@dataclass(frozen=True, slots=True)
class NodeConfig:
    """Protocol settings of the node (``config/sim_node.yaml``, section ``node``)."""

    watchdog_s: float = bounded(0.010, gt=0.0, le=10.0)
    status_period_s: float = bounded(0.050, gt=0.0, le=10.0)
    injection_enabled: bool = True
    #: FAULT_INJECT is accepted from this arbitration id only (the tool's)
    injection_id: int = bounded(0x6E1, ge=0, le=0x7FF)
    #: hex key file for FAULT_INJECT authentication (dbc/secoc.py); relative paths from
    #: the working directory; null: no authentication
    injection_key_file: str | None = None
    #: accepted distance of a request's freshness value from the node's clock
    injection_freshness_window_s: float = bounded(1.0, gt=0.0, le=60.0)
    max_counter_delta: int = bounded(3, ge=1, le=14)
    #: SUPPLY_DATA (the supply transducer's reading) every this long; 0: the node has no
    #: supply transducer and sends none
    supply_period_s: float = bounded(0.010, ge=0.0, le=10.0)
    #: the rod position of the axis' reference (index) mark [m]: SENSOR_DATA.ReferenceMark
    #: is set in the sample after the rod passed it; null: the axis has none
    reference_mark_m: float | None = None


@dataclass(frozen=True, slots=True)
class MachineConfig:
    """The machine's controller, which the sim node stands in for (``config/sim_node.yaml``,
    section ``machine``): its MACHINE_STATUS, the permission for the service's active
    standstill tests (granted by default, as a machine at rest would)."""

    test_permit: bool = True
    #: MACHINE_STATUS every this long; 0: the machine sends none (the service then never
    #: runs an active test)
    period_s: float = bounded(0.010, ge=0.0, le=10.0)


@dataclass(frozen=True, slots=True)
class TimingConfig:
    mode: Literal["realtime", "lockstep"] = "realtime"
    lockstep_timeout_s: float = bounded(0.1, gt=0.0, le=60.0)


@dataclass(frozen=True, slots=True)
class SimNodeConfig:
    plant: str = "plant.yaml"
    scenario: str | None = None
    seed: int = bounded(1, ge=0)
    bus: BusConfig = field(default_factory=BusConfig)
    node: NodeConfig = field(default_factory=NodeConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)
    machine: MachineConfig = field(default_factory=MachineConfig)


def default_path() -> Path:
    return repo_config_dir() / "sim_node.yaml"


def load_sim_node_config(path: str | Path | None = None) -> tuple[SimNodeConfig, Path]:
    """The node config and the resolved plant file path. Raises ConfigError."""
    p = Path(path) if path is not None else default_path()
    cfg = from_mapping(SimNodeConfig, load_yaml(p), source=str(p))
    plant = Path(cfg.plant)
    if not plant.is_absolute():
        plant = p.parent / plant
    return cfg, plant
