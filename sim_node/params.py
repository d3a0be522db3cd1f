"""Plant parameters (the simulator's truth), parsed from ``config/plant.yaml``.

All values SI. ``to_array`` packs the physical parameters into the flat float64 vector
that the compiled right-hand side reads; the index constants below name its slots.
The optional ``realism:`` section (:class:`Realism`) adds the behaviour a real axis shows
(docs/plant_model.md, "Realism"); every field defaults to "off", and with all of them off
the simulator computes exactly what it computed before the section existed.
"""

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
import numpy.typing as npt

from dbc.config_io import bounded, from_mapping, load_yaml, repo_config_dir

_T = TypeVar("_T")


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
class Realism:
    """What a real axis shows beyond the reference model (docs/reference_plant.md, section 5;
    docs/plant_model.md, "Realism"). Every default is "off"; a magnitude of 0 switches its
    effect off exactly (the compiled model branches on it)."""

    #: first-order lag of the pressure transducers (both chambers and the supply) [s]
    pressure_sensor_lag_s: float = bounded(0.0, ge=0.0, le=0.01)
    #: supply pressure falls by this times the flow drawn from the supply port [Pa/(m^3/s)]
    supply_droop_pa_per_m3_per_s: float = bounded(0.0, ge=0.0, le=1.0e10)
    #: pump ripple on the supply pressure: amplitude [Pa] and frequency [Hz]
    supply_ripple_pa: float = bounded(0.0, ge=0.0, le=1.0e6)
    supply_ripple_hz: float = bounded(0.0, ge=0.0, le=1000.0)
    #: Stribeck friction: static level F_s [N] (None: equal to the Coulomb level, i.e. off)
    static_friction_n: float | None = bounded(None, ge=0.0)
    #: Stribeck velocity v_s [m/s] (inert while F_s = F_c)
    stribeck_velocity_m_per_s: float = bounded(0.005, gt=0.0, le=1.0)
    #: null underlap: flow gain of each of the four underlap openings at x_v = 0
    #: [m^3/(s sqrt(Pa))] (0: off) and the spool travel over which they close [1]
    underlap_flow_gain_m3_per_s_sqrt_pa: float = bounded(0.0, ge=0.0, le=1.0e-8)
    underlap_width: float = bounded(0.02, gt=0.0, le=0.5)
    #: entrained air, volume fraction at atmospheric pressure [1] (0: beta_e constant)
    air_fraction: float = bounded(0.0, ge=0.0, le=0.1)
    #: external load force on the rod: constant [N] plus a sine of this amplitude [N] and
    #: period [s], held over each period like the disturbance
    load_force_n: float = bounded(0.0, ge=-1.0e4, le=1.0e4)
    load_force_amplitude_n: float = bounded(0.0, ge=0.0, le=1.0e4)
    load_force_period_s: float = bounded(10.0, gt=0.0)


@dataclass(frozen=True, slots=True)
class PlantConfig:
    mechanics: Mechanics
    hydraulics: Hydraulics
    valve: Valve
    initial: Initial
    sensors: Sensors
    disturbance: Disturbance
    timing: Timing
    realism: Realism = dataclasses.field(default_factory=Realism)

    def __post_init__(self) -> None:
        fs = self.realism.static_friction_n
        if fs is not None and fs < self.mechanics.coulomb_friction_n:
            raise ValueError(
                f"realism.static_friction_n ({fs} N) must be at least "
                f"mechanics.coulomb_friction_n ({self.mechanics.coulomb_friction_n} N)"
            )

    @property
    def static_friction_n(self) -> float:
        """F_s in force: the realism value, or F_c when Stribeck friction is off."""
        fs = self.realism.static_friction_n
        return self.mechanics.coulomb_friction_n if fs is None else fs

    def with_overrides(self, overrides: "PlantOverrides") -> "PlantConfig":
        """This plant with the Monte Carlo / scenario overrides applied (None keeps the plant
        file's value). Raises ValueError if the result is inconsistent (e.g. F_s < F_c)."""
        o = overrides
        m, h, v, s, r = self.mechanics, self.hydraulics, self.valve, self.sensors, self.realism
        m = _replaced(m, o, mass_kg="mass_kg",
                      viscous_damping_n_s_per_m="viscous_damping_n_s_per_m",
                      coulomb_friction_n="coulomb_friction_n")
        h = _replaced(h, o, bulk_modulus_pa="bulk_modulus_pa",
                      internal_leakage_m3_per_s_pa="internal_leakage_m3_per_s_pa",
                      external_leakage_1_m3_per_s_pa="external_leakage_1_m3_per_s_pa",
                      external_leakage_2_m3_per_s_pa="external_leakage_2_m3_per_s_pa",
                      supply_pressure_pa="supply_pressure_pa")
        v = _replaced(v, o, natural_frequency_rad_per_s="valve_natural_frequency_rad_per_s",
                      damping_ratio="valve_damping_ratio")
        s = _replaced(s, o, position_noise_std_m="position_noise_std_m",
                      pressure_noise_std_pa="pressure_noise_std_pa")
        r = _replaced(r, o, **{name: name for name in _REALISM_OVERRIDES})
        if overrides.flow_gain_factor is not None:
            f = overrides.flow_gain_factor
            v = dataclasses.replace(
                v,
                flow_gain_1_m3_per_s_sqrt_pa=v.flow_gain_1_m3_per_s_sqrt_pa * f,
                flow_gain_2_m3_per_s_sqrt_pa=v.flow_gain_2_m3_per_s_sqrt_pa * f,
            )
        return dataclasses.replace(self, mechanics=m, hydraulics=h, valve=v, sensors=s, realism=r)


def _replaced(obj: _T, overrides: "PlantOverrides", **fields: str) -> _T:
    """``obj`` with each field ``name`` replaced by ``overrides.<fields[name]>`` unless None
    (the same object when nothing is replaced)."""
    changes = {name: getattr(overrides, attr) for name, attr in fields.items()
               if getattr(overrides, attr) is not None}
    return dataclasses.replace(obj, **changes) if changes else obj  # type: ignore[type-var]


@dataclass(frozen=True, slots=True)
class PlantOverrides:
    """Per-run replacements of truth values (Monte Carlo draws, scenario ``plant:``); None
    keeps the plant file's value. Units as in the plant file's keys; ``flow_gain_factor``
    multiplies k_q1 and k_q2."""

    mass_kg: float | None = bounded(None, gt=0.0)
    viscous_damping_n_s_per_m: float | None = bounded(None, ge=0.0)
    bulk_modulus_pa: float | None = bounded(None, gt=0.0)
    internal_leakage_m3_per_s_pa: float | None = bounded(None, ge=0.0)
    flow_gain_factor: float | None = bounded(None, gt=0.0)
    # valve (valve.*)
    valve_natural_frequency_rad_per_s: float | None = bounded(None, gt=0.0)
    valve_damping_ratio: float | None = bounded(None, gt=0.0)
    # friction (mechanics.coulomb_friction_n, realism.*)
    coulomb_friction_n: float | None = bounded(None, ge=0.0)
    static_friction_n: float | None = bounded(None, ge=0.0)
    stribeck_velocity_m_per_s: float | None = bounded(None, gt=0.0, le=1.0)
    # leakage to tank (hydraulics.*)
    external_leakage_1_m3_per_s_pa: float | None = bounded(None, ge=0.0)
    external_leakage_2_m3_per_s_pa: float | None = bounded(None, ge=0.0)
    # supply (hydraulics.supply_pressure_pa, realism.*)
    supply_pressure_pa: float | None = bounded(None, gt=0.0)
    supply_droop_pa_per_m3_per_s: float | None = bounded(None, ge=0.0, le=1.0e10)
    supply_ripple_pa: float | None = bounded(None, ge=0.0, le=1.0e6)
    supply_ripple_hz: float | None = bounded(None, ge=0.0, le=1000.0)
    # valve null, oil, load (realism.*)
    underlap_flow_gain_m3_per_s_sqrt_pa: float | None = bounded(None, ge=0.0, le=1.0e-8)
    underlap_width: float | None = bounded(None, gt=0.0, le=0.5)
    air_fraction: float | None = bounded(None, ge=0.0, le=0.1)
    load_force_n: float | None = bounded(None, ge=-1.0e4, le=1.0e4)
    load_force_amplitude_n: float | None = bounded(None, ge=0.0, le=1.0e4)
    load_force_period_s: float | None = bounded(None, gt=0.0)
    # sensors (realism.pressure_sensor_lag_s, sensors.*)
    pressure_sensor_lag_s: float | None = bounded(None, ge=0.0, le=0.01)
    position_noise_std_m: float | None = bounded(None, ge=0.0)
    pressure_noise_std_pa: float | None = bounded(None, ge=0.0)

    def __post_init__(self) -> None:
        # from_mapping checks the limits of values read from YAML; this checks them for
        # overrides built in code (Monte Carlo draws, campaigns) as well
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            x = float(value)
            m = f.metadata
            if not (math.isfinite(x) and x >= m.get("ge", -math.inf) and x <= m.get("le", math.inf)
                    and x > m.get("gt", -math.inf) and x < m.get("lt", math.inf)):
                raise ValueError(f"{f.name} = {value} is out of range {dict(m)}")


#: PlantOverrides fields that replace the Realism field of the same name.
_REALISM_OVERRIDES = (
    "static_friction_n", "stribeck_velocity_m_per_s", "supply_droop_pa_per_m3_per_s",
    "supply_ripple_pa", "supply_ripple_hz", "underlap_flow_gain_m3_per_s_sqrt_pa",
    "underlap_width", "air_fraction", "load_force_n", "load_force_amplitude_n",
    "load_force_period_s", "pressure_sensor_lag_s",
)


def load_plant(path: str | Path | None = None) -> PlantConfig:
    """Load ``config/plant.yaml`` (or ``path``). Raises ConfigError."""
    p = Path(path) if path is not None else repo_config_dir() / "plant.yaml"
    return from_mapping(PlantConfig, load_yaml(p), source=str(p))


# Slots of the packed parameter vector read by sim_node.plant (float64).
I_MASS, I_DAMP, I_FC, I_VC, I_A1, I_A2, I_XMIN, I_XMAX, I_KSTOP, I_CSTOP = range(10)
I_VH1, I_VH2, I_BETA, I_PS, I_PR, I_CTM, I_CEM1, I_CEM2 = range(10, 18)
I_PRELIEF, I_KRELIEF, I_PCAV, I_DPLIN = range(18, 22)
I_KQ1, I_KQ2, I_WV, I_ZV = range(22, 26)
# realism (appended, so the slots above, which faults.py writes, keep their places)
I_FS, I_VS = range(26, 28)  # static friction, Stribeck velocity
I_KDROOP, I_RIPPLE, I_RIPPLE_HZ = range(28, 31)  # supply droop, ripple amplitude, frequency
I_KU, I_XU = range(31, 33)  # underlap flow gain, underlap width
I_AIR = 33  # entrained air fraction at atmospheric pressure
I_TAU_P = 34  # pressure-sensor lag time constant
I_NULL = 35  # the spool position of the hydraulic null [1] (0: healthy; a null-shift fault)
N_PARAMS = 36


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
    r = cfg.realism
    p[I_FS] = cfg.static_friction_n
    p[I_VS] = r.stribeck_velocity_m_per_s
    p[I_KDROOP] = r.supply_droop_pa_per_m3_per_s
    p[I_RIPPLE] = r.supply_ripple_pa
    p[I_RIPPLE_HZ] = r.supply_ripple_hz
    p[I_KU] = r.underlap_flow_gain_m3_per_s_sqrt_pa
    p[I_XU] = r.underlap_width
    p[I_AIR] = r.air_fraction
    p[I_TAU_P] = r.pressure_sensor_lag_s
    p[I_NULL] = 0.0
    return p
