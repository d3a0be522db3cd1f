"""The active standstill tests' settings (``fdi.tests``; docs/fdi.md, "Active standstill
tests", the constants and their reasons)."""

from dataclasses import dataclass, field

from dbc.config_io import bounded


@dataclass(frozen=True, slots=True)
class NullMapConfig:
    """The valve's null as commissioning mapped it (docs/standstill_tests.md, B): the
    identified null command, the edges' conductances g_PA, g_AT, g_PB, g_BT
    [m^3/(s sqrt(Pa))] and the underlap width (the defaults: a critical-centre valve)."""

    command: float = bounded(0.0, ge=-0.2, le=0.2)
    conductances_m3_per_s_sqrt_pa: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    underlap_width: float = bounded(0.02, gt=0.0, le=0.5)
    #: how far the null may lie from ``command`` on a healthy axis, fraction of the
    #: stroke: the valve datasheet's null bias (1 %) until commissioning maps it
    tolerance: float = bounded(0.01, gt=0.0, le=0.2)


@dataclass(frozen=True, slots=True)
class StandstillTestConfig:
    """The active standstill tests (service/active_tests/, docs/fdi.md, "Active standstill
    tests"): their timing, excitation, limits and decision. The reason for each value is
    in docs/fdi.md's table of constants."""

    #: the closed-loop hold at the paused reference before a test's first phase
    hold_settle_s: float = bounded(0.3, gt=0.0)
    #: the closed-loop hold after the test, before the trajectory resumes
    resume_s: float = bounded(0.3, ge=0.0)
    #: a test never moves the rod reading more than this from where its first phase began
    max_motion_m: float = bounded(5.0e-4, gt=0.0)
    #: an open-loop phase ends early once the reading has moved this share of the limit
    phase_motion_share: float = bounded(0.8, gt=0.0, lt=1.0)
    #: the valve at its null
    null_hold_s: float = bounded(0.8, gt=0.0)
    #: the flow step: each of its two steps (out and back), and the travel it aims at
    flow_step_s: float = bounded(0.12, gt=0.0)
    flow_step_travel_m: float = bounded(2.0e-4, gt=0.0)
    #: the pressure step: each of its two pulses, the speed it aims at, the valve closed after
    pressure_pulse_s: float = bounded(0.015, gt=0.0)
    pressure_pulse_speed_m_per_s: float = bounded(0.008, gt=0.0)
    closed_after_pulse_s: float = bounded(0.15, gt=0.0)
    #: the valve at null between the steps
    between_steps_s: float = bounded(0.08, gt=0.0)
    #: the continuity equations are integrated over windows of this length
    integration_window_s: float = bounded(0.005, gt=0.0)
    #: the readings' noise (sensor datasheets; a commissioning's rest noise may replace them)
    pressure_noise_pa: float = bounded(5.0e3, gt=0.0)
    position_noise_m: float = bounded(2.0e-6, gt=0.0)
    #: the best hypothesis's whitened residual sum at most this share of the next one's
    distinct_ratio: float = bounded(0.5, gt=0.0, le=1.0)
    #: a hypothesis explains the data when its fit lowers the whitened residual sum by at
    #: least this (chi-square with one degree of freedom: 25 is 5 sigma)
    significance: float = bounded(25.0, gt=0.0)
    #: at_dwell: the reference at rest (speed below this) for ``dwell_settle_s``
    dwell_speed_m_per_s: float = bounded(1.0e-3, gt=0.0)
    dwell_settle_s: float = bounded(0.2, ge=0.0)
    null_map: NullMapConfig = field(default_factory=lambda: NullMapConfig())
