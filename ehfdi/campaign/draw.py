"""One randomized campaign run, drawn from its seed (docs/campaign.md has the classes).

Everything is drawn independently per run: the true plant (every parameter the service
holds as a set, uniform in it, plus the realism sets of ``config/service.yaml``'s
``realism:`` section: the bounds are read from the service's config, never copied), the
reference, the fault (none in ``HEALTHY_SHARE`` of the runs; else one kind, its size
log-uniform over the class's range, step or ramp, onset anywhere that leaves
``AFTER_ONSET_S`` of run after it, cleared in a fifth of the runs, a second fault of another
class in a tenth), and bus trouble in a fifth of the runs.
"""

import math
from dataclasses import dataclass

import numpy as np

from dbc.catalogue import CAMPAIGN_DRAWS, DrawScale
from dbc.messages import FaultKind, IsolatedFault
from ehfdi.scenario import Scenario, ScenarioFault
from service.config import Bounds, ServiceConfig
from service.trajectory import TrajectoryConfig
from sim_node.params import PlantOverrides

RUN_S = 24.0
"""Length of every run [s]."""
HEALTHY_SHARE = 0.3
AFTER_ONSET_S = 6.0
"""Run left after a fault's onset (and its ramp) [s]: time to detect, isolate, accommodate."""
FIRST_ONSET_S = 3.0
"""No fault before this [s]: the loop settles, the identification has its first windows."""
CLEARED_SHARE = 0.2
SECOND_FAULT_SHARE = 0.1
BUS_TROUBLE_SHARE = 0.2
MAX_RAMP_S = 4.0
#: the reference's speed the axis can follow with margin: 70 % of the rated flow's
#: velocity on the rod side at 3.5 MPa across a land (docs/campaign.md)
MAX_REFERENCE_SPEED_M_PER_S = 0.24
MAX_REFERENCE_ACCELERATION_M_PER_S2 = 3.0


@dataclass(frozen=True, slots=True)
class FaultClass:
    """One class of faults the campaign injects (from the catalogue, dbc/catalogue.py): its
    simulator kind, what the service should isolate, the range its size is drawn from
    (log-uniform; see ``size_of``), how the size becomes the simulator's magnitude, and its
    family (a second fault is of another family)."""

    name: str
    kind: FaultKind
    expected: IsolatedFault
    low: float
    high: float
    signed: bool
    scale: DrawScale
    family: str


#: the classes and their size ranges (dbc/catalogue.py, CampaignDraw). Sizes: leakage
#: coefficients [m^3/(s Pa)]; air and water, the fraction by which beta leaves its healthy
#: set; valve gain, the fraction the flow gain falls below its set; biases [Pa]; drift [m/s]
FAULT_CLASSES = tuple(FaultClass(d.name, d.kind, spec.fault, d.low, d.high, d.signed, d.scale,
                                 spec.family.value) for spec, d in CAMPAIGN_DRAWS)
CLASSES = {c.name: c for c in FAULT_CLASSES}
#: classes that are the same component family: a second fault is of another family
FAMILY = {c.name: c.family for c in FAULT_CLASSES}


@dataclass(frozen=True, slots=True)
class DrawnFault:
    fault_class: str
    size: float
    """The class's size (see FAULT_CLASSES); the simulator's magnitude is ``magnitude``."""
    magnitude: float | None
    onset_s: float
    ramp_s: float
    clear_s: float | None


@dataclass(frozen=True, slots=True)
class BusTrouble:
    loss: float
    """Share of frames lost, both directions."""
    delay_share: float
    """Share of sensor frames delayed by 1..3 periods (reordered)."""
    outage_start_s: float
    outage_s: float


@dataclass(frozen=True, slots=True)
class CampaignRun:
    seed: int
    scenario: Scenario
    faults: tuple[DrawnFault, ...]
    bus: BusTrouble | None
    trajectory: str
    """A short description of the reference, for the report."""


def uniform(rng: np.random.Generator, b: Bounds) -> float:
    return float(rng.uniform(b.min, b.max)) if b.max > b.min else b.min


def log_uniform(rng: np.random.Generator, low: float, high: float) -> float:
    return float(math.exp(rng.uniform(math.log(low), math.log(high)))) if high > low else low


def draw_plant(rng: np.random.Generator, cfg: ServiceConfig) -> PlantOverrides:
    """The true plant: every set of the service's config, uniformly."""
    m, r = cfg.model, cfg.realism
    kq = m.flow_gain_m3_per_s_sqrt_pa
    rated_flow = kq.nominal * math.sqrt(m.rated_pressure_drop_pa)
    coulomb = uniform(rng, m.coulomb_friction_n)
    noise = uniform(rng, r.noise_scale)
    underlap = uniform(rng, r.underlap_flow_fraction) * rated_flow
    # the underlap's flow at null with 3.5 MPa across it: k_u sqrt(3.5 MPa)
    return PlantOverrides(
        mass_kg=uniform(rng, m.mass_kg),
        viscous_damping_n_s_per_m=uniform(rng, m.viscous_damping_n_s_per_m),
        bulk_modulus_pa=uniform(rng, m.bulk_modulus_pa),
        internal_leakage_m3_per_s_pa=uniform(rng, m.internal_leakage_m3_per_s_pa),
        flow_gain_factor=uniform(rng, kq) / kq.nominal,
        valve_natural_frequency_rad_per_s=uniform(rng, r.valve_natural_frequency_rad_per_s),
        valve_damping_ratio=uniform(rng, r.valve_damping_ratio),
        coulomb_friction_n=coulomb,
        static_friction_n=coulomb + uniform(rng, r.static_friction_excess_n),
        stribeck_velocity_m_per_s=uniform(rng, r.stribeck_velocity_m_per_s),
        external_leakage_1_m3_per_s_pa=uniform(rng, m.external_leakage_1_m3_per_s_pa),
        external_leakage_2_m3_per_s_pa=uniform(rng, m.external_leakage_2_m3_per_s_pa),
        supply_pressure_pa=uniform(rng, r.supply_pressure_pa),
        supply_droop_pa_per_m3_per_s=uniform(rng, r.supply_droop_at_rated_flow_pa) / rated_flow,
        supply_ripple_pa=uniform(rng, r.supply_ripple_pa),
        supply_ripple_hz=uniform(rng, r.supply_ripple_hz),
        underlap_flow_gain_m3_per_s_sqrt_pa=underlap / math.sqrt(m.rated_pressure_drop_pa),
        underlap_width=uniform(rng, r.underlap_width),
        air_fraction=uniform(rng, r.air_fraction),
        load_force_n=uniform(rng, m.lumped_force_n),
        load_force_amplitude_n=uniform(rng, r.load_variation_n),
        load_force_period_s=uniform(rng, r.load_variation_period_s),
        pressure_sensor_lag_s=uniform(rng, r.pressure_sensor_lag_s),
        position_noise_std_m=r.position_noise_std_m * noise,
        pressure_noise_std_pa=r.pressure_noise_std_pa * noise,
    )


def draw_trajectory(rng: np.random.Generator) -> tuple[TrajectoryConfig, str]:
    """A sine, point-to-point moves or a multi-sine, inside what the valve can follow."""
    kind = int(rng.integers(3))
    if kind == 0:
        frequency = float(rng.uniform(0.2, 1.5))
        amplitude = float(rng.uniform(0.01, 0.08))
        amplitude = _feasible(amplitude, frequency)
        return (TrajectoryConfig(kind="sine", amplitude_m=amplitude, frequency_hz=frequency),
                f"sine {amplitude * 1e3:.0f} mm {frequency:.2f} Hz")
    if kind == 1:
        move = float(rng.uniform(0.5, 2.0))
        dwell = float(rng.uniform(0.0, 3.0))
        start = float(rng.uniform(-0.04, 0.0))
        # septic move: peak speed 2.19 d / T, peak acceleration 7.51 d / T^2
        stroke = min(float(rng.uniform(0.01, 0.08)), MAX_REFERENCE_SPEED_M_PER_S * move / 2.19,
                     MAX_REFERENCE_ACCELERATION_M_PER_S2 * move * move / 7.51)
        return (TrajectoryConfig(kind="point_to_point", start_m=start, end_m=start + stroke,
                                 move_s=move, dwell_s=dwell),
                f"moves {stroke * 1e3:.0f} mm in {move:.2f} s, dwell {dwell:.1f} s")
    n = int(rng.integers(2, 4))
    freqs = sorted(float(f) for f in rng.uniform(0.2, 1.5, n))
    amps = [float(a) for a in rng.uniform(0.005, 0.03, n)]
    amps = [_feasible(a, f) / n for a, f in zip(amps, freqs, strict=True)]
    desc = "multisine " + " + ".join(f"{a * 1e3:.0f} mm {f:.2f} Hz" for a, f in zip(amps, freqs,
                                                                                  strict=True))
    return (TrajectoryConfig(kind="multisine", multisine_amplitudes_m=tuple(amps),
                             multisine_frequencies_hz=tuple(freqs)), desc)


def _feasible(amplitude: float, frequency: float) -> float:
    """The amplitude capped so the sine's speed and acceleration stay followable."""
    w = 2.0 * math.pi * frequency
    return min(amplitude, MAX_REFERENCE_SPEED_M_PER_S / w, MAX_REFERENCE_ACCELERATION_M_PER_S2 / (w * w))


def magnitude_of(c: FaultClass, size: float, cfg: ServiceConfig) -> float | None:
    """The simulator's magnitude for a class's size."""
    m = cfg.model
    if c.scale is DrawScale.BELOW_BULK_MODULUS_SET:
        return m.bulk_modulus_pa.min * (1.0 - size)
    if c.scale is DrawScale.ABOVE_BULK_MODULUS_SET:
        return m.bulk_modulus_pa.max * (1.0 + size)
    if c.scale is DrawScale.BELOW_FLOW_GAIN_SET:
        q = m.flow_gain_m3_per_s_sqrt_pa
        return q.min / q.nominal * (1.0 - size)
    if c.scale is DrawScale.NONE:
        return None
    return size


def draw_fault(rng: np.random.Generator, cfg: ServiceConfig, onset_low: float, onset_high: float,
               exclude_family: str | None = None) -> DrawnFault:
    classes = [c for c in FAULT_CLASSES if FAMILY[c.name] != exclude_family]
    c = classes[int(rng.integers(len(classes)))]
    size = log_uniform(rng, c.low, c.high)
    if c.signed and rng.random() < 0.5:
        size = -size
    ramp = 0.0 if rng.random() < 0.5 or c.scale is DrawScale.NONE else float(rng.uniform(0.0, MAX_RAMP_S))
    onset = float(rng.uniform(onset_low, max(onset_low, onset_high - ramp)))
    return DrawnFault(c.name, size, magnitude_of(c, abs(size) if not c.signed else size, cfg),
                      onset, ramp, None)


def draw_run(seed: int, cfg: ServiceConfig) -> CampaignRun:
    """The run of ``seed`` (the same seed gives the same run)."""
    rng = np.random.default_rng(np.random.SeedSequence([20261215, seed]))
    plant = draw_plant(rng, cfg)
    trajectory, desc = draw_trajectory(rng)
    faults: list[DrawnFault] = []
    if rng.random() >= HEALTHY_SHARE:
        second = rng.random() < SECOND_FAULT_SHARE
        last_onset = RUN_S - AFTER_ONSET_S if not second else RUN_S - 2 * AFTER_ONSET_S - MAX_RAMP_S
        first = draw_fault(rng, cfg, FIRST_ONSET_S, last_onset)
        if rng.random() < CLEARED_SHARE and not second:
            clear = first.onset_s + first.ramp_s + float(rng.uniform(3.0, AFTER_ONSET_S - 1.0))
            first = DrawnFault(first.fault_class, first.size, first.magnitude, first.onset_s,
                               first.ramp_s, clear)
        faults.append(first)
        if second:
            low = first.onset_s + first.ramp_s + AFTER_ONSET_S
            faults.append(draw_fault(rng, cfg, low, RUN_S - AFTER_ONSET_S,
                                     exclude_family=FAMILY[first.fault_class]))
    bus = None
    if rng.random() < BUS_TROUBLE_SHARE:
        bus = BusTrouble(float(rng.uniform(0.0, 0.1)), float(rng.uniform(0.0, 0.05)),
                         float(rng.uniform(FIRST_ONSET_S, RUN_S - 2.0)), float(rng.uniform(0.0, 0.1)))
    scenario = Scenario(f"campaign-{seed}", duration_s=RUN_S, seed=seed, trajectory=trajectory,
                        plant=plant, faults=tuple(
                            ScenarioFault(kind=CLASSES[f.fault_class].kind, magnitude=f.magnitude,
                                          ramp_s=f.ramp_s, onset_s=f.onset_s, clear_s=f.clear_s)
                            for f in faults))
    return CampaignRun(seed, scenario, tuple(faults), bus, desc)
