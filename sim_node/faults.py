"""Simulated faults: the catalogue, their time profiles, and how they change the plant.

A fault is a :class:`FaultSpec` (kind, magnitude in the kind's unit, ramp time) that becomes
active at an onset time, either scheduled by a scenario or injected on command, and stays
until cleared. Component faults replace one physical parameter; sensor faults add to or
freeze one measurement. Profiles (docs/plant_model.md, section "Faults"):

- step (ramp_s = 0): the new value from onset on;
- ramp: value(t) = healthy + (target - healthy) * min(1, (t - onset) / ramp_s);
- position drift: bias(t) = rate * (t - onset), no limit;
- stuck: the reading taken at onset, held.

Parameters change at period boundaries (the plant holds parameters over one 1 ms period).
"""

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbc.config_io import ConfigError, bounded, from_mapping, load_yaml, repo_config_dir
from dbc.messages import FaultKind, IsolatedFault
from sim_node import params

#: Kinds that replace a plant parameter, and the slot they replace.
PARAMETER_SLOT: Mapping[FaultKind, int] = {
    FaultKind.INTERNAL_LEAKAGE: params.I_CTM,
    FaultKind.BULK_MODULUS: params.I_BETA,
    FaultKind.EXTERNAL_LEAKAGE_1: params.I_CEM1,
    FaultKind.EXTERNAL_LEAKAGE_2: params.I_CEM2,
    FaultKind.VALVE_NULL_SHIFT: params.I_NULL,
}
#: Kinds whose magnitude is a leakage coefficient (not negative).
LEAKAGE_KINDS = frozenset({FaultKind.INTERNAL_LEAKAGE, FaultKind.EXTERNAL_LEAKAGE_1,
                           FaultKind.EXTERNAL_LEAKAGE_2})
STUCK_KINDS = frozenset({FaultKind.P1_STUCK, FaultKind.P2_STUCK, FaultKind.POSITION_STUCK})
#: Unit of the magnitude per kind (for messages and --help).
UNITS: Mapping[FaultKind, str] = {
    FaultKind.INTERNAL_LEAKAGE: "m^3/(s Pa), new C_tm",
    FaultKind.BULK_MODULUS: "Pa, new beta_e",
    FaultKind.EXTERNAL_LEAKAGE_1: "m^3/(s Pa), new C_em1",
    FaultKind.EXTERNAL_LEAKAGE_2: "m^3/(s Pa), new C_em2",
    FaultKind.P1_BIAS: "Pa, added to P1",
    FaultKind.P2_BIAS: "Pa, added to P2",
    FaultKind.POSITION_DRIFT: "m/s, drift rate of the position reading",
    FaultKind.POSITION_BIAS: "m, added to the position",
    FaultKind.VALVE_GAIN: "factor on k_q1 and k_q2",
    FaultKind.VALVE_NULL_SHIFT: "fraction of the spool stroke, the hydraulic null's new position",
    FaultKind.P1_STUCK: "none",
    FaultKind.P2_STUCK: "none",
    FaultKind.POSITION_STUCK: "none",
}


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """What to inject. ``magnitude`` is None only for stuck sensors."""

    kind: FaultKind
    magnitude: float | None = None
    ramp_s: float = bounded(0.0, ge=0.0)

    def __post_init__(self) -> None:
        check_magnitude(self.kind, self.magnitude)


def check_magnitude(kind: FaultKind, magnitude: float | None) -> None:
    """Raise ValueError when ``magnitude`` is not valid for ``kind``."""
    if kind in STUCK_KINDS:
        if magnitude is not None:
            raise ValueError(f"{kind.name} takes no magnitude")
        return
    if magnitude is None or not np.isfinite(magnitude):
        raise ValueError(f"{kind.name} needs a finite magnitude ({UNITS[kind]})")
    if kind in LEAKAGE_KINDS and magnitude < 0.0:
        raise ValueError(f"{kind.name}: a leakage coefficient cannot be negative")
    if kind in (FaultKind.BULK_MODULUS, FaultKind.VALVE_GAIN) and magnitude <= 0.0:
        raise ValueError(f"{kind.name}: magnitude must be positive")


@dataclass(frozen=True, slots=True)
class CatalogueEntry:
    kind: FaultKind
    expected: IsolatedFault
    description: str
    magnitude: float | None = None
    ramp_s: float = bounded(0.0, ge=0.0)

    def __post_init__(self) -> None:
        check_magnitude(self.kind, self.magnitude)

    def spec(self, magnitude: float | None = None, ramp_s: float | None = None) -> FaultSpec:
        return FaultSpec(
            self.kind,
            self.magnitude if magnitude is None else magnitude,
            self.ramp_s if ramp_s is None else ramp_s,
        )


def load_catalogue(path: str | Path | None = None) -> dict[str, CatalogueEntry]:
    """The fault catalogue ``config/faults.yaml``: id -> entry. Raises ConfigError."""
    p = Path(path) if path is not None else repo_config_dir() / "faults.yaml"
    data = load_yaml(p)
    if not isinstance(data, dict):
        raise ConfigError(str(p), "(top level)", "must map fault ids to entries")
    return {
        str(fid): from_mapping(CatalogueEntry, entry, source=str(p), path=str(fid))
        for fid, entry in data.items()
    }


@dataclass(slots=True)
class ActiveFault:
    spec: FaultSpec
    onset_s: float
    healthy: float  # parameter value before the fault (component faults), else 0

    def fraction(self, t_s: float) -> float:
        """Ramp fraction in [0, 1] at time t_s."""
        if self.spec.ramp_s <= 0.0:
            return 1.0
        return min(1.0, max(0.0, (t_s - self.onset_s) / self.spec.ramp_s))


@dataclass(frozen=True, slots=True)
class SensorEffects:
    """What the active sensor faults do to the readings at one instant."""

    position_bias_m: float = 0.0
    p1_bias_pa: float = 0.0
    p2_bias_pa: float = 0.0
    position_stuck: bool = False
    p1_stuck: bool = False
    p2_stuck: bool = False


NO_EFFECTS = SensorEffects()


class FaultState:
    """The faults active on the simulated axis (at most one per kind)."""

    def __init__(self, healthy_params: np.ndarray) -> None:
        self._healthy = healthy_params.copy()
        self._active: dict[FaultKind, ActiveFault] = {}

    @property
    def active(self) -> Mapping[FaultKind, ActiveFault]:
        return self._active

    def active_mask(self) -> int:
        """Bit k set when fault kind k is active (FAULT_INJECT_ACK.ActiveFaults)."""
        mask = 0
        for kind in self._active:
            mask |= 1 << int(kind)
        return mask & 0xFFFF

    def inject(self, spec: FaultSpec, t_s: float) -> None:
        """Activate ``spec`` at t_s, replacing an active fault of the same kind."""
        healthy = 0.0
        slot = PARAMETER_SLOT.get(spec.kind)
        if slot is not None:
            healthy = float(self._healthy[slot])
        self._active[spec.kind] = ActiveFault(spec, t_s, healthy)

    def clear(self, kind: FaultKind) -> bool:
        """Remove the fault of ``kind``; False if none was active."""
        return self._active.pop(kind, None) is not None

    def clear_all(self) -> None:
        self._active.clear()

    def plant_params(self, t_s: float, out: np.ndarray) -> bool:
        """Write the parameter vector in force at t_s into ``out``; True if it differs from
        the healthy one."""
        out[:] = self._healthy
        changed = False
        for kind, fault in self._active.items():
            r = fault.fraction(t_s)
            slot = PARAMETER_SLOT.get(kind)
            if slot is not None:
                target = float(fault.spec.magnitude)  # type: ignore[arg-type]
                out[slot] = fault.healthy + (target - fault.healthy) * r
                changed = True
            elif kind is FaultKind.VALVE_GAIN:
                factor = 1.0 + (float(fault.spec.magnitude) - 1.0) * r  # type: ignore[arg-type]
                out[params.I_KQ1] = self._healthy[params.I_KQ1] * factor
                out[params.I_KQ2] = self._healthy[params.I_KQ2] * factor
                changed = True
        return changed

    def sensor_effects(self, t_s: float) -> SensorEffects:
        """Biases and stuck flags of the active sensor faults at t_s."""
        if not self._active:
            return NO_EFFECTS
        pos = p1 = p2 = 0.0
        for kind, fault in self._active.items():
            mag = fault.spec.magnitude or 0.0
            if kind is FaultKind.P1_BIAS:
                p1 += mag * fault.fraction(t_s)
            elif kind is FaultKind.P2_BIAS:
                p2 += mag * fault.fraction(t_s)
            elif kind is FaultKind.POSITION_BIAS:
                pos += mag * fault.fraction(t_s)
            elif kind is FaultKind.POSITION_DRIFT:
                pos += mag * max(0.0, t_s - fault.onset_s)
        return SensorEffects(
            position_bias_m=pos,
            p1_bias_pa=p1,
            p2_bias_pa=p2,
            position_stuck=FaultKind.POSITION_STUCK in self._active,
            p1_stuck=FaultKind.P1_STUCK in self._active,
            p2_stuck=FaultKind.P2_STUCK in self._active,
        )


@dataclass(frozen=True, slots=True)
class ScheduledFault:
    """A fault a scenario injects at ``onset_s`` and optionally clears at ``clear_s``."""

    spec: FaultSpec
    onset_s: float
    clear_s: float | None = None


def pending_events(schedule: Iterable[ScheduledFault]) -> list[tuple[float, int, ScheduledFault]]:
    """Time-ordered (time, 0=inject / 1=clear, fault) events of a schedule."""
    events: list[tuple[float, int, ScheduledFault]] = []
    for item in schedule:
        events.append((item.onset_s, 0, item))
        if item.clear_s is not None:
            events.append((item.clear_s, 1, item))
    events.sort(key=lambda e: (e[0], e[1]))
    return events
