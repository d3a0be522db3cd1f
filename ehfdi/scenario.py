"""Scenarios: what a run does (trajectory, faults, seed, duration, plant overrides).

``config/scenarios/NAME.yaml``; ``load_scenario`` takes a name or a path. A fault is a
catalogue id (``id: L1``, size and ramp from ``config/faults.yaml``, either overridable) or
an explicit ``kind`` with ``magnitude`` and ``ramp_s``.
"""

from dataclasses import dataclass, field
from pathlib import Path

from dbc.config_io import ConfigError, bounded, from_mapping, load_yaml, repo_config_dir
from dbc.messages import FaultKind
from service.trajectory import TrajectoryConfig
from sim_node.faults import CatalogueEntry, FaultSpec, ScheduledFault, load_catalogue
from sim_node.params import PlantOverrides


@dataclass(frozen=True, slots=True)
class ScenarioFault:
    id: str | None = None
    kind: FaultKind | None = None
    magnitude: float | None = None
    ramp_s: float | None = bounded(None, ge=0.0)
    onset_s: float = bounded(8.0, ge=0.0)
    clear_s: float | None = bounded(None, ge=0.0)

    def __post_init__(self) -> None:
        if (self.id is None) == (self.kind is None):
            raise ValueError("a fault needs exactly one of 'id' (catalogue) or 'kind'")
        if self.clear_s is not None and self.clear_s <= self.onset_s:
            raise ValueError("clear_s must be after onset_s")


@dataclass(frozen=True, slots=True)
class Scenario:
    name: str
    description: str = ""
    duration_s: float = bounded(20.0, gt=0.0, le=86400.0)
    seed: int = bounded(1, ge=0)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    faults: tuple[ScenarioFault, ...] = ()
    plant: PlantOverrides = field(default_factory=PlantOverrides)
    #: the node has a supply transducer (sends SUPPLY_DATA as config/sim_node.yaml says);
    #: False: it sends none, the service bounds the supply by its set
    supply_sensor: bool = True
    #: the axis has a reference (index) mark at this rod position [m] (None: none)
    reference_mark_m: float | None = None

    def schedule(self, catalogue: dict[str, CatalogueEntry] | None = None) -> tuple[ScheduledFault, ...]:
        """The faults as a simulator schedule. Raises ConfigError for an unknown fault id."""
        cat = catalogue if catalogue is not None else load_catalogue()
        out = []
        for i, f in enumerate(self.faults):
            if f.id is not None:
                if f.id not in cat:
                    raise ConfigError(self.name, f"faults[{i}].id",
                                      f"unknown fault id {f.id!r} (known: {', '.join(cat)})")
                spec = cat[f.id].spec(f.magnitude, f.ramp_s)
            else:
                assert f.kind is not None
                try:
                    spec = FaultSpec(f.kind, f.magnitude, f.ramp_s or 0.0)
                except ValueError as exc:
                    raise ConfigError(self.name, f"faults[{i}]", str(exc)) from None
            out.append(ScheduledFault(spec, f.onset_s, f.clear_s))
        return tuple(out)


def scenario_dir() -> Path:
    return repo_config_dir() / "scenarios"


def available_scenarios() -> list[str]:
    return sorted(p.stem for p in scenario_dir().glob("*.yaml"))


def load_scenario(name_or_path: str) -> Scenario:
    """A scenario by name (``config/scenarios/NAME.yaml``) or by file path. Raises ConfigError."""
    p = Path(name_or_path)
    if not (p.suffix in (".yaml", ".yml") or p.exists()):
        p = scenario_dir() / f"{name_or_path}.yaml"
        if not p.exists():
            raise ConfigError(name_or_path, "", "no such scenario (known: "
                              + ", ".join(available_scenarios()) + ")")
    scenario = from_mapping(Scenario, load_yaml(p), source=str(p))
    scenario.schedule()  # validate fault ids now, with the file's name in the error
    return scenario
