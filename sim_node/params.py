"""Plant parameters (the simulator's truth), parsed from ``config/plant.yaml``.

All values SI. ``to_array`` packs the physical parameters into the flat float64 vector
that the compiled right-hand side reads; the index constants below name its slots.
"""

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from dbc.config_io import bounded, from_mapping, load_yaml, repo_config_dir


@dataclass(frozen=True, slots=True)
class Mechanics:
    mass_kg: float = bounded(gt=0.0)
    viscous_damping_n_s_per_m: float = bounded(ge=0.0)
    coulomb_friction_n: float = bounded(ge=0.0)
    coulomb_smoothing_m_per_s: float = bounded(gt=0.0)
    area_head_m2: float = bounded(gt=0.0)
    area_rod_m2: float = bounded(gt=0.0)
    position_min_m: float = bounded(lt=0.0)
    position_max_m: float = bounded(gt=0.0)
    end_stop_stiffness_n_per_m: float = bounded(gt=0.0)
    end_stop_damping_n_s_per_m: float = bounded(ge=0.0)


@dataclass(frozen=True, slots=True)
class Hydraulics:
    volume_head_m3: float = bounded(gt=0.0)
    volume_rod_m3: float = bounded(gt=0.0)
    bulk_modulus_pa: float = bounded(gt=0.0)
    supply_pressure_pa: float = bounded(gt=0.0)
    return_pressure_pa: float = bounded(ge=0.0)
    internal_leakage_m3_per_s_pa: float = bounded(ge=0.0)
    external_leakage_1_m3_per_s_pa: float = bounded(ge=0.0)
    external_leakage_2_m3_per_s_pa: float = bounded(ge=0.0)
    relief_pressure_pa: float = bounded(gt=0.0)
    relief_conductance_m3_per_s_pa: float = bounded(ge=0.0)
    cavitation_pressure_pa: float = bounded(gt=0.0)
    flow_linear_region_pa: float = bounded(gt=0.0)

    def __post_init__(self) -> None:
        if self.return_pressure_pa >= self.supply_pressure_pa:
            raise ValueError("return_pressure_pa must be below supply_pressure_pa")
        if self.relief_pressure_pa < self.supply_pressure_pa:
            raise ValueError("relief_pressure_pa must be at least supply_pressure_pa")


@dataclass(frozen=True, slots=True)
class Valve:
    flow_gain_1_m3_per_s_sqrt_pa: float = bounded(gt=0.0)
    flow_gain_2_m3_per_s_sqrt_pa: float = bounded(gt=0.0)
    natural_frequency_rad_per_s: float = bounded(gt=0.0)
    damping_ratio: float = bounded(gt=0.0)
    command_min: float = bounded(-1.0, ge=-1.0, le=0.0)
    command_max: float = bounded(1.0, ge=0.0, le=1.0)


@dataclass(frozen=True, slots=True)
class Initial:
    position_m: float
    velocity_m_per_s: float
    pressure_head_pa: float = bounded(ge=0.0)
    pressure_rod_pa: float = bounded(ge=0.0)


@dataclass(frozen=True, slots=True)
class Sensors:
    position_range_m: tuple[float, float]
    pressure_range_pa: tuple[float, float]
    position_resolution_m: float = bounded(gt=0.0)
    position_noise_std_m: float = bounded(ge=0.0)
    pressure_resolution_pa: float = bounded(gt=0.0)
    pressure_noise_std_pa: float = bounded(ge=0.0)

    def __post_init__(self) -> None:
        for name in ("position_range_m", "pressure_range_pa"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name} must be [low, high] with low < high")


@dataclass(frozen=True, slots=True)
class Disturbance:
    sine_amplitude_n: float = bounded(ge=0.0)
    sine_frequency_hz: float = bounded(ge=0.0)
    noise_std_n: float = bounded(ge=0.0)
    noise_bandwidth_hz: float = bounded(gt=0.0)


@dataclass(frozen=True, slots=True)
class Timing:
    period_s: float = bounded(gt=0.0, le=0.1)
    substeps: int = bounded(ge=1, le=1000)


@dataclass(frozen=True, slots=True)
class PlantConfig:
    mechanics: Mechanics
    hydraulics: Hydraulics
    valve: Valve
    initial: Initial
    sensors: Sensors
    disturbance: Disturbance
    timing: Timing

    def with_overrides(self, overrides: "PlantOverrides") -> "PlantConfig":
        """This plant with the Monte Carlo / scenario overrides applied."""
        m, h, v = self.mechanics, self.hydraulics, self.valve
        if overrides.mass_kg is not None:
            m = dataclasses.replace(m, mass_kg=overrides.mass_kg)
        if overrides.viscous_damping_n_s_per_m is not None:
            m = dataclasses.replace(m, viscous_damping_n_s_per_m=overrides.viscous_damping_n_s_per_m)
        if overrides.bulk_modulus_pa is not None:
            h = dataclasses.replace(h, bulk_modulus_pa=overrides.bulk_modulus_pa)
        if overrides.internal_leakage_m3_per_s_pa is not None:
            h = dataclasses.replace(
                h, internal_leakage_m3_per_s_pa=overrides.internal_leakage_m3_per_s_pa
            )
        if overrides.flow_gain_factor is not None:
            f = overrides.flow_gain_factor
            v = dataclasses.replace(
                v,
                flow_gain_1_m3_per_s_sqrt_pa=v.flow_gain_1_m3_per_s_sqrt_pa * f,
                flow_gain_2_m3_per_s_sqrt_pa=v.flow_gain_2_m3_per_s_sqrt_pa * f,
            )
        return dataclasses.replace(self, mechanics=m, hydraulics=h, valve=v)


@dataclass(frozen=True, slots=True)
class PlantOverrides:
    """Per-run replacements of healthy truth values (Monte Carlo draws)."""

    mass_kg: float | None = bounded(None, gt=0.0)
    viscous_damping_n_s_per_m: float | None = bounded(None, ge=0.0)
    bulk_modulus_pa: float | None = bounded(None, gt=0.0)
    internal_leakage_m3_per_s_pa: float | None = bounded(None, ge=0.0)
    flow_gain_factor: float | None = bounded(None, gt=0.0)


def load_plant(path: str | Path | None = None) -> PlantConfig:
    """Load ``config/plant.yaml`` (or ``path``). Raises ConfigError."""
    p = Path(path) if path is not None else repo_config_dir() / "plant.yaml"
    return from_mapping(PlantConfig, load_yaml(p), source=str(p))


# Slots of the packed parameter vector read by sim_node.plant (float64).
I_MASS, I_DAMP, I_FC, I_VC, I_A1, I_A2, I_XMIN, I_XMAX, I_KSTOP, I_CSTOP = range(10)
I_VH1, I_VH2, I_BETA, I_PS, I_PR, I_CTM, I_CEM1, I_CEM2 = range(10, 18)
I_PRELIEF, I_KRELIEF, I_PCAV, I_DPLIN = range(18, 22)
I_KQ1, I_KQ2, I_WV, I_ZV = range(22, 26)
N_PARAMS = 26


def to_array(cfg: PlantConfig) -> npt.NDArray[np.float64]:
    """Pack the physical parameters into the vector the compiled model reads."""
    m, h, v = cfg.mechanics, cfg.hydraulics, cfg.valve
    p = np.empty(N_PARAMS)
    p[I_MASS] = m.mass_kg
    p[I_DAMP] = m.viscous_damping_n_s_per_m
    p[I_FC] = m.coulomb_friction_n
    p[I_VC] = m.coulomb_smoothing_m_per_s
    p[I_A1] = m.area_head_m2
    p[I_A2] = m.area_rod_m2
    p[I_XMIN] = m.position_min_m
    p[I_XMAX] = m.position_max_m
    p[I_KSTOP] = m.end_stop_stiffness_n_per_m
    p[I_CSTOP] = m.end_stop_damping_n_s_per_m
    p[I_VH1] = h.volume_head_m3
    p[I_VH2] = h.volume_rod_m3
    p[I_BETA] = h.bulk_modulus_pa
    p[I_PS] = h.supply_pressure_pa
    p[I_PR] = h.return_pressure_pa
    p[I_CTM] = h.internal_leakage_m3_per_s_pa
    p[I_CEM1] = h.external_leakage_1_m3_per_s_pa
    p[I_CEM2] = h.external_leakage_2_m3_per_s_pa
    p[I_PRELIEF] = h.relief_pressure_pa
    p[I_KRELIEF] = h.relief_conductance_m3_per_s_pa
    p[I_PCAV] = h.cavitation_pressure_pa
    p[I_DPLIN] = h.flow_linear_region_pa
    p[I_KQ1] = v.flow_gain_1_m3_per_s_sqrt_pa
    p[I_KQ2] = v.flow_gain_2_m3_per_s_sqrt_pa
    p[I_WV] = v.natural_frequency_rad_per_s
    p[I_ZV] = v.damping_ratio
    return p
