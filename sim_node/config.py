"""``config/sim_node.yaml``: the simulated node's own configuration."""

from dataclasses import dataclass, field
from pathlib import Path

from service.bus import BusConfig
from service.config_io import bounded, from_mapping, load_yaml, repo_config_dir
from sim_node.node import NodeConfig
from sim_node.runtime import TimingConfig


@dataclass(frozen=True, slots=True)
class SimNodeConfig:
    plant: str = "plant.yaml"
    scenario: str | None = None
    seed: int = bounded(1, ge=0)
    bus: BusConfig = field(default_factory=BusConfig)
    node: NodeConfig = field(default_factory=NodeConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)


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
