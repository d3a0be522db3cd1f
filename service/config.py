"""``config/service.yaml``: everything the service knows (never the simulator's truth).

The model section holds the nominal values and uncertainty sets of docs/reference_plant.md
("What the service may assume"); the controller sections hold gains. Parsed once into
frozen dataclasses (dbc/config_io.py).
"""

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

from dbc.bus import BusConfig
from dbc.config_io import bounded, from_mapping, load_yaml, repo_config_dir
from service.active_tests.config import StandstillTestConfig
from service.commissioning.standstill_config import StandstillConfig
from service.normal_config import NormalBehaviourConfig, validate_table
from service.trajectory import TrajectoryConfig


@dataclass(frozen=True, slots=True)
class Bounds:
    """A nominal value and its uncertainty set [min, max]."""

    nominal: float
    min: float
    max: float

    def __post_init__(self) -> None:
        if not self.min <= self.nominal <= self.max:
            raise ValueError(f"need min <= nominal <= max, got {self.min}, {self.nominal}, {self.max}")


def _fixed(value: float) -> Bounds:
    return Bounds(value, value, value)


@dataclass(frozen=True, slots=True)
class RealismConfig:
    """What a real axis may show around its datasheet values (docs/reference_plant.md,
    section 5): the service's sets for the effects its model does not have. The campaign
    (``ehfdi campaign``) draws the simulator's truth from these sets; the defaults are the
    ideal axis (every set a single point)."""

    valve_natural_frequency_rad_per_s: Bounds = field(default_factory=lambda: _fixed(628.0))
    valve_damping_ratio: Bounds = field(default_factory=lambda: _fixed(0.7))
    pressure_sensor_lag_s: Bounds = field(default_factory=lambda: _fixed(0.0))
    supply_pressure_pa: Bounds = field(default_factory=lambda: _fixed(7.0e6))
    #: supply pressure drop at the valve's rated flow [Pa] (linear in the flow drawn)
    supply_droop_at_rated_flow_pa: Bounds = field(default_factory=lambda: _fixed(0.0))
    supply_ripple_pa: Bounds = field(default_factory=lambda: _fixed(0.0))
    supply_ripple_hz: Bounds = field(default_factory=lambda: _fixed(150.0))
    #: static friction above Coulomb [N] (Stribeck)
    static_friction_excess_n: Bounds = field(default_factory=lambda: _fixed(0.0))
    stribeck_velocity_m_per_s: Bounds = field(default_factory=lambda: _fixed(0.005))
    #: cross-port flow at null as a fraction of the rated flow (underlap)
    underlap_flow_fraction: Bounds = field(default_factory=lambda: _fixed(0.0))
    #: underlap width as a fraction of the spool stroke
    underlap_width: Bounds = field(default_factory=lambda: _fixed(0.02))
    #: entrained air, volume fraction at atmospheric pressure
    air_fraction: Bounds = field(default_factory=lambda: _fixed(0.0))
    #: a slowly varying external load's amplitude [N] (its mean is in model.lumped_force_n)
    load_variation_n: Bounds = field(default_factory=lambda: _fixed(0.0))
    load_variation_period_s: Bounds = field(default_factory=lambda: _fixed(10.0))
    #: sensor noise as a multiple of the datasheet's (fdi noise bands are sized on it)
    noise_scale: Bounds = field(default_factory=lambda: _fixed(1.0))
    #: position and pressure sensor noise of the datasheet (standard deviations)
    position_noise_std_m: float = bounded(1.0e-6, ge=0.0)
    pressure_noise_std_pa: float = bounded(5.0e3, ge=0.0)


@dataclass(frozen=True, slots=True)
class ModelConfig:
    """Geometry (known) and uncertain parameters of the axis, SI units."""

    mass_kg: Bounds
    viscous_damping_n_s_per_m: Bounds
    coulomb_friction_n: Bounds
    lumped_force_n: Bounds
    bulk_modulus_pa: Bounds
    flow_gain_m3_per_s_sqrt_pa: Bounds
    internal_leakage_m3_per_s_pa: Bounds
    external_leakage_1_m3_per_s_pa: Bounds
    external_leakage_2_m3_per_s_pa: Bounds
    area_head_m2: float = bounded(gt=0.0)
    area_rod_m2: float = bounded(gt=0.0)
    volume_head_m3: float = bounded(gt=0.0)
    volume_rod_m3: float = bounded(gt=0.0)
    supply_pressure_pa: float = bounded(gt=0.0)
    return_pressure_pa: float = bounded(ge=0.0)
    position_limit_m: float = bounded(gt=0.0)
    coulomb_smoothing_m_per_s: float = bounded(gt=0.0)
    force_uncertainty_n: float = bounded(ge=0.0)
    flow_uncertainty_fraction: float = bounded(ge=0.0, le=1.0)
    rated_pressure_drop_pa: float = bounded(gt=0.0)


@dataclass(frozen=True, slots=True)
class ArcConfig:
    """Gains of the adaptive robust controller (docs/controller.md)."""

    adaptation_rates: tuple[float, float, float, float, float, float]
    k1_per_s: float = bounded(gt=0.0)
    k2s: float = bounded(gt=0.0)
    k3s: float = bounded(gt=0.0)
    w3: float = bounded(gt=0.0)
    velocity_observer_rad_per_s: float = bounded(gt=0.0)
    pressure_scale_pa: float = bounded(1.0e5, gt=0.0)
    adapt: bool = True
    predict_delay: bool = True
    prediction_horizon_s: float = bounded(0.001, ge=0.0, le=0.02)
    #: alpha2' includes d alpha2/d theta_hat . theta_hat' (docs/controller.md, section C)
    alpha2_with_adaptation: bool = False
    #: no adaptation while the reference is slower than this (at rest nothing excites the
    #: estimates and static friction would wind theta_2 up; docs/controller.md, "Margins")
    adapt_min_speed_m_per_s: float = bounded(0.0, ge=0.0)


@dataclass(frozen=True, slots=True)
class PidConfig:
    """PID + velocity feed-forward baseline: u = kp e + ki int e + kd de/dt + kff v_d."""

    kp_per_m: float = bounded(ge=0.0)
    ki_per_m_s: float = bounded(ge=0.0)
    kd_s_per_m: float = bounded(ge=0.0)
    kff_s_per_m: float = bounded(ge=0.0)
    derivative_filter_hz: float = bounded(gt=0.0)
    integrator_limit: float = bounded(gt=0.0)


@dataclass(frozen=True, slots=True)
class RegressorConfig:
    """The spool model and the regressor filter of the batch least squares (docs/fdi.md,
    section B); the observer bank filters with the same H(s)."""

    #: valve datasheet: spool bandwidth and damping
    valve_omega_rad_per_s: float = bounded(628.0, gt=0.0)
    valve_damping: float = bounded(0.7, gt=0.0)
    #: regressor filter H(s) = lam / (s + lam)
    filter_rad_per_s: float = bounded(50.0, gt=0.0)


@dataclass(frozen=True, slots=True)
class BlsConfig:
    """The windowed batch least squares and its component decisions (docs/fdi.md,
    section B). ``k_sigma`` is also the confidence multiple of the adaptive residual
    thresholds and of the observer bank's learnt thresholds."""

    window_s: float = bounded(0.3, gt=0.0)
    force_window_s: float = bounded(1.0, gt=0.0)
    hop_s: float = bounded(0.05, gt=0.0)
    pe_min_leak: float = bounded(1e-3, ge=0.0)
    pe_min_chambers: float = bounded(1e-4, ge=0.0)
    pe_min_force: float = bounded(5e-3, ge=0.0)
    covariance_inflation: float = bounded(2.0, gt=0.0)
    k_sigma: float = bounded(4.0, gt=0.0)
    relative_margin: float = bounded(0.1, ge=0.0)
    component_persistence: int = bounded(3, ge=1)
    leak_stability_windows: int = bounded(8, ge=2)

    def __post_init__(self) -> None:
        # the batch-LS windows are sums of hop-long blocks (service/fdi/bls.py)
        for name in ("window_s", "force_window_s"):
            ratio = getattr(self, name) / self.hop_s
            if abs(ratio - round(ratio)) > 1e-6:
                raise ValueError(f"{name} ({getattr(self, name)} s) must be a whole multiple of "
                                 f"hop_s ({self.hop_s} s)")


@dataclass(frozen=True, slots=True)
class ResidualConfig:
    """The adaptive robust state reconstructions and their residual thresholds
    (docs/fdi.md, section A; service/fdi/arsr.py)."""

    arsr_gain_per_s: float = bounded(200.0, gt=0.0)
    velocity_arsr_gain_per_s: float = bounded(50.0, gt=0.0)
    pressure_noise_band_pa: float = bounded(25e3, ge=0.0)
    velocity_noise_band_m_per_s: float = bounded(2e-3, ge=0.0)
    velocity_error_bound_m_per_s: float = bounded(5e-3, ge=0.0)
    persistence_samples: int = bounded(5, ge=1)


@dataclass(frozen=True, slots=True)
class JumpConfig:
    """The pressure step (sensor bias) check on the reconstruction residuals."""

    jump_threshold_pa: float = bounded(1.0e5, gt=0.0)
    jump_other_ratio: float = bounded(0.3, gt=0.0, le=1.0)
    jump_confirm_s: float = bounded(0.02, ge=0.0)


@dataclass(frozen=True, slots=True)
class StuckConfig:
    """The stuck sensor check (service/fdi/sensors.py)."""

    stuck_samples: int = bounded(30, ge=2)


@dataclass(frozen=True, slots=True)
class DriftConfig:
    """The isolation of a position drift or a pressure bias from the observer bank: the
    drift floor of its thresholds, its baseline and its confirmation (docs/fdi.md, S)."""

    drift_threshold_m_per_s: float = bounded(1e-3, gt=0.0)
    drift_confirm_s: float = bounded(0.5, ge=0.0)
    drift_estimate_tau_s: float = bounded(5.0, gt=0.0)
    drift_baseline_tau_s: float = bounded(20.0, gt=0.0)
    drift_baseline_min_s: float = bounded(2.0, ge=0.0)


@dataclass(frozen=True, slots=True)
class ObserverConfig:
    """The sensor observer bank (docs/fdi.md, S; service/fdi/observers.py)."""

    observer_tau_s: float = bounded(1.0, gt=0.0)
    bias_threshold_pa: float = bounded(3e4, gt=0.0)
    observer_null_opening: float = bounded(0.03, ge=0.0, lt=1.0)


@dataclass(frozen=True, slots=True)
class NullShiftConfig:
    """The valve's hydraulic null from the command at rest (docs/fdi.md, "Valve null
    shift"): windows of rest, the null's healthy set, the confirmation."""

    #: one estimate per this much rest
    null_window_s: float = bounded(0.25, gt=0.0)
    #: a window is at rest when the position reading spans less than this [m]
    null_rest_band_m: float = bounded(1e-4, gt=0.0)
    #: the first rest windows after a move are skipped (the pressures settle)
    null_settle_windows: int = bounded(0, ge=0)
    #: windows in a row beyond the healthy set -> detected and isolated
    null_persistence_windows: int = bounded(2, ge=1)
    #: the valve's healthy null offset (its datasheet's null bias), fraction of the stroke
    healthy_null_offset: float = bounded(0.01, ge=0.0, lt=1.0)


@dataclass(frozen=True, slots=True)
class DecisionConfig:
    """The decision over detection, isolation and clearing (service/fdi/decision.py)."""

    isolation_timeout_s: float = bounded(3.0, gt=0.0)
    clear_windows: int = bounded(10, ge=1)
    restart_quiet_s: float = bounded(2.0, ge=0.0)
    #: after a late sample (its command reached the node a period late): no new alarm and
    #: no drift-window sample for this long (docs/bus_faults.md, "Late samples")
    late_quiet_s: float = bounded(0.1, ge=0.0)


@dataclass(frozen=True, slots=True)
class FdiConfig:
    """Fault detection and isolation settings (docs/fdi.md), one section per stage."""

    #: a section's key given directly under ``fdi:`` loads into its section with a warning
    #: (dbc/config_io.py)
    accepts_flat_section_keys: ClassVar[bool] = True

    enabled: bool = True
    #: ``learnt``: the residual alarms from the CUSUMs of the learnt normal behaviour
    #: (docs/normal_behaviour.md) on the adaptive reconstructions
    variant: Literal["adaptive", "fixed", "learnt"] = "adaptive"
    compare_variants: bool = False
    #: the wanted mean time between false alarms of the learnt variant's residuals [s]
    mean_time_between_false_alarms_s: float = bounded(1.0e6, gt=0.0)
    normal: NormalBehaviourConfig = field(default_factory=NormalBehaviourConfig)
    #: the learnt table (``ehfdi learn``); None: not learnt
    normal_behaviour: dict[str, Any] | None = None
    regressors: RegressorConfig = field(default_factory=RegressorConfig)
    bls: BlsConfig = field(default_factory=BlsConfig)
    residuals: ResidualConfig = field(default_factory=ResidualConfig)
    jump: JumpConfig = field(default_factory=JumpConfig)
    stuck: StuckConfig = field(default_factory=StuckConfig)
    drift: DriftConfig = field(default_factory=DriftConfig)
    observers: ObserverConfig = field(default_factory=ObserverConfig)
    null_shift: NullShiftConfig = field(default_factory=NullShiftConfig)
    decision: DecisionConfig = field(default_factory=DecisionConfig)
    #: when the active standstill tests run: at a detection, at the reference's next
    #: dwell, or never (isolation in motion only); each needs the machine's permission
    active_tests: Literal["on_detection", "at_dwell", "never"] = "on_detection"
    tests: StandstillTestConfig = field(default_factory=StandstillTestConfig)

    def __post_init__(self) -> None:
        if self.normal_behaviour is not None:
            validate_table(self.normal_behaviour)
        elif self.variant == "learnt":
            raise ValueError("variant learnt needs a learnt table, fdi.normal_behaviour "
                             "(ehfdi learn writes it into an axis profile)")


@dataclass(frozen=True, slots=True)
class AccommodationConfig:
    """Fault accommodation (docs/accommodation.md)."""

    enabled: bool = True
    #: act only on a confirmed isolation (an active test, two detectors agreeing, or a
    #: detector whose evidence needs no test); off: on every isolation, as the seed does
    confirmed_only: bool = True
    ramp_s: float = bounded(0.3, gt=0.0)
    max_internal_leakage_m3_per_s_pa: float = bounded(5e-11, gt=0.0)
    max_contamination_fraction: float = bounded(0.8, gt=0.0, lt=1.0)
    leakage_adaptation_rate: float = bounded(2.0, ge=0.0)
    identified_band: float = bounded(0.25, ge=0.0, lt=1.0)
    identified_tau_s: float = bounded(1.0, gt=0.0)
    position_drift: bool = False
    #: compensate a water contamination (Theorem 3 upwards); off: reported only
    compensate_water: bool = True
    #: the most a position correction may move the axis without an absolute reference
    max_position_correction_m: float = bounded(0.005, gt=0.0)
    #: an unconfirmed position drift on an axis without a reference mark: the axis is held
    #: once the offset built up since the drift began reaches this (half the 2 mm the
    #: believed position may be off, the other half for the estimate's own error)
    drift_hold_m: float = bounded(0.001, gt=0.0)
    #: the rod position of the axis' reference (index) mark [m], which the node reports
    #: passing (SENSOR_DATA.ReferenceMark); None: the axis has none
    reference_mark_m: float | None = None
    #: the accommodation check (docs/accommodation.md, "The check"): tracking over
    #: ``check_window_s`` after ``check_settle_s`` must stay within ``check_ratio`` of the
    #: healthy tracking before the detection (its mean square averaged over
    #: ``check_baseline_tau_s``), or below ``check_floor_m``
    check_settle_s: float = bounded(1.0, ge=0.0)
    check_window_s: float = bounded(5.0, gt=0.0)
    check_ratio: float = bounded(2.0, gt=1.0)
    check_floor_m: float = bounded(1e-4, ge=0.0)
    check_baseline_tau_s: float = bounded(5.0, gt=0.0)


@dataclass(frozen=True, slots=True)
class OscillationConfig:
    """Run-time oscillation detection and reaction (docs/controller.md, "Oscillation at
    run time")."""

    enabled: bool = True
    cutoff_hz: float = bounded(10.0, gt=0.0)
    tau_s: float = bounded(0.5, gt=0.0)
    threshold: float = bounded(0.2, gt=0.0, le=1.0)
    #: the gains k1, k2s, k3s are multiplied by this after a detection
    gain_factor: float = bounded(0.5, gt=0.0, le=1.0)


@dataclass(frozen=True, slots=True)
class RuntimeConfig:
    period_s: float = bounded(0.001, gt=0.0, le=0.1)
    sensor_timeout_s: float = bounded(0.005, gt=0.0, le=10.0)
    status_period_s: float = bounded(0.05, gt=0.0, le=10.0)
    fault_status_period_s: float = bounded(0.1, gt=0.0, le=10.0)
    max_counter_delta: int = bounded(3, ge=1, le=14)
    degraded_hold_s: float = bounded(1.0, ge=0.0)
    safe_command_period_s: float = bounded(0.01, gt=0.0)
    #: no supply reading (SUPPLY_DATA) this long: the supply is bounded by its set again
    supply_timeout_s: float = bounded(0.05, gt=0.0, le=10.0)
    #: a sensor frame of a real-time node arriving this much later than the earliest phase
    #: seen is late: its command misses the node's next period (0: not checked)
    late_threshold_s: float = bounded(0.0005, ge=0.0, le=1.0)
    #: the machine's permission for an active test (MACHINE_STATUS, every 10 ms) missing
    #: this long: withdrawn (as it is at once by a frame refusing it or a rejected frame)
    test_permit_timeout_s: float = bounded(0.05, gt=0.0, le=10.0)


@dataclass(frozen=True, slots=True)
class DeviceConfig:
    """The device profile of the axis (docs/cia408.md): ``dbc``, the project's own DBC
    node; ``cia408``, a CANopen valve with the CiA 408 profile."""

    profile: Literal["dbc", "cia408"] = "dbc"
    #: the EDS/DCF of the CiA 408 valve (relative paths from the working directory); null:
    #: the simulated valve's (dbc/ehfdi_valve.eds)
    dictionary: str | None = None
    node_id: int = bounded(1, ge=1, le=127)
    #: the service's own CANopen node id (its heartbeat 0x700 + id, which the valve consumes)
    master_node_id: int = bounded(127, ge=1, le=127)
    #: the SYNC period: a whole number of runtime periods (1, 2 or 5 ms on a 1 ms runtime)
    cycle_s: float = bounded(0.001, gt=0.0, le=0.1)
    valve_heartbeat_ms: int = bounded(50, ge=0, le=65535)
    #: the master's heartbeat period; the valve watches it with twice this (0: not watched)
    master_heartbeat_ms: int = bounded(100, ge=0, le=32767)
    #: no valve heartbeat for this long: its samples are not taken (communication loss)
    heartbeat_timeout_s: float = bounded(0.25, gt=0.0, le=60.0)
    #: 0x1019: the SYNC carries a counter 1..overflow (0: no counter)
    sync_counter_overflow: int = bounded(16, ge=0, le=240)
    #: 0x1007, the synchronous window written at boot: this fraction of the cycle (0: no
    #: window; a valve without 0x1007 is left as it is). A synchronous PDO that would leave
    #: later is not sent (CiA 301): the master would read it as the answer to its next SYNC
    sync_window_fraction: float = bounded(0.5, ge=0.0, le=1.0)
    #: the supply pressure TPDO every this many SYNCs (0: the valve has no supply transducer)
    supply_every_cycles: int = bounded(10, ge=0, le=240)
    boot_timeout_s: float = bounded(2.0, gt=0.0, le=600.0)
    #: an SDO request of the boot unanswered this long fails it (canopen's client)
    sdo_timeout_s: float = bounded(0.5, gt=0.0, le=60.0)

    def __post_init__(self) -> None:
        if self.node_id == self.master_node_id:
            raise ValueError(f"node_id and master_node_id are both {self.node_id}")
        if self.node_id == 0x10:
            # SERVICE_STATUS 0x710, FAULT_STATUS 0x090, FAULT_ESTIMATE 0x290 and
            # FAULT_CONFIDENCE 0x490 sit on node 16's heartbeat, EMCY, TPDO2 and TPDO4
            # identifiers, the machine's MACHINE_STATUS 0x210 on its RPDO1
            raise ValueError("node_id 16 collides with the service's own frames "
                             "(0x090, 0x210, 0x290, 0x490, 0x710)")


@dataclass(frozen=True, slots=True)
class ServiceConfig:
    model: ModelConfig
    arc: ArcConfig
    pid: PidConfig
    controller: Literal["arc", "pid"] = "arc"
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    fdi: FdiConfig = field(default_factory=FdiConfig)
    accommodation: AccommodationConfig = field(default_factory=AccommodationConfig)
    bus: BusConfig = field(default_factory=BusConfig)
    realism: RealismConfig = field(default_factory=RealismConfig)
    oscillation: OscillationConfig = field(default_factory=OscillationConfig)
    device: DeviceConfig = field(default_factory=DeviceConfig)
    #: the standstill tests of commissioning (run with ``trajectory.standstill_tests``)
    standstill: StandstillConfig = field(default_factory=StandstillConfig)

    def __post_init__(self) -> None:
        if self.device.profile == "cia408":
            # one sample per SYNC: every discretisation of the pipeline (reconstructions,
            # filters, the controller's step, persistence counts) is in that period
            # (docs/cia408.md, "Cycle times"); ``at_cycle`` sets both
            if not math.isclose(self.device.cycle_s, self.runtime.period_s):
                raise ValueError(f"device.cycle_s {self.device.cycle_s} s differs from "
                                 f"runtime.period_s {self.runtime.period_s} s: the service "
                                 "samples once per SYNC cycle, so the two must be equal")
            if self.runtime.sensor_timeout_s <= 2.0 * self.device.cycle_s:
                raise ValueError(f"runtime.sensor_timeout_s {self.runtime.sensor_timeout_s} s "
                                 f"must exceed two SYNC cycles ({2 * self.device.cycle_s} s)")
        # the reconstructions and their bounds are stepped by forward Euler over one period
        # (service/fdi/arsr.py): stable and a bound of the residual only for k T < 1
        for name in ("arsr_gain_per_s", "velocity_arsr_gain_per_s"):
            k_t = getattr(self.fdi.residuals, name) * self.runtime.period_s
            if not k_t < 1.0:
                raise ValueError(f"fdi.residuals.{name} x runtime.period_s = {k_t:g} must be "
                                 "below 1")


#: the largest k T of a reconstruction gain ``at_cycle`` keeps: forward Euler's residual
#: bound is within 10 % of the continuous one up to k T = 0.2 (service/fdi/arsr.py), the
#: shipped 1 ms tuning's pressure reconstruction (200 /s)
ARSR_MAX_GAIN_TIMES_PERIOD = 0.2


def at_cycle(cfg: ServiceConfig, cycle_s: float) -> ServiceConfig:
    """``cfg`` for a CiA 408 valve cycled every ``cycle_s``: the service samples once per
    SYNC, so the sample period becomes the cycle; the sensor timeout keeps its number of
    samples; a reconstruction gain whose k T would pass ARSR_MAX_GAIN_TIMES_PERIOD is
    lowered to it (docs/cia408.md, "Cycle times"). Everything else is kept."""
    scale = cycle_s / cfg.runtime.period_s
    res = cfg.fdi.residuals
    cap = ARSR_MAX_GAIN_TIMES_PERIOD / cycle_s
    return dataclasses.replace(
        cfg, device=dataclasses.replace(cfg.device, profile="cia408", cycle_s=cycle_s),
        runtime=dataclasses.replace(cfg.runtime, period_s=cycle_s,
                                    sensor_timeout_s=cfg.runtime.sensor_timeout_s * scale),
        fdi=dataclasses.replace(cfg.fdi, residuals=dataclasses.replace(
            res, arsr_gain_per_s=min(res.arsr_gain_per_s, cap),
            velocity_arsr_gain_per_s=min(res.velocity_arsr_gain_per_s, cap))))


def default_service_path() -> Path:
    return repo_config_dir() / "service.yaml"


def load_service_config(path: str | Path | None = None) -> ServiceConfig:
    """Load ``config/service.yaml`` (or ``path``). Raises ConfigError."""
    p = Path(path) if path is not None else default_service_path()
    return from_mapping(ServiceConfig, load_yaml(p), source=str(p))
