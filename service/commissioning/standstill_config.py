"""Settings of the standstill tests of commissioning (docs/standstill_tests.md).

Imports only dbc.config_io and the standard library, so that service/config.py can hold it
as the service config's ``standstill:`` section. Every value is SI; each default's reason is
in docs/standstill_tests.md, "Constants". The settings are grouped in sections; a section's
key given directly under ``standstill:`` is moved into its section (dbc/config_io.py).
"""

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

from dbc.config_io import bounded


@dataclass(frozen=True, slots=True)
class ApproachConfig:
    """The approach to the end stop and the stall that ends it."""

    #: approach: speed aimed at [m/s], a reading above the maximum aborts
    approach_speed_m_per_s: float = bounded(0.04, gt=0.0, le=0.5)
    approach_max_speed_m_per_s: float = bounded(0.1, gt=0.0, le=1.0)
    #: the approach's opening ramps up over this [s] (a step would ring the load's hydraulic
    #: resonance past the maximum speed)
    approach_ramp_s: float = bounded(0.2, ge=0.0)
    #: the approach gives up (abort) after this much travel [m] or time [s]
    approach_max_stroke_m: float = bounded(0.25, gt=0.0)
    approach_timeout_s: float = bounded(10.0, gt=0.0)
    #: supply-to-chamber pressure drop assumed when sizing the approach opening [Pa]
    approach_pressure_drop_pa: float = bounded(3.5e6, gt=0.0)
    #: the rod has stalled once its speed stays below this for stall_time_s
    stall_speed_m_per_s: float = bounded(2.0e-3, gt=0.0)
    stall_time_s: float = bounded(0.1, gt=0.0)

    def __post_init__(self) -> None:
        if self.approach_max_speed_m_per_s <= self.approach_speed_m_per_s:
            raise ValueError("approach_max_speed_m_per_s must exceed approach_speed_m_per_s")


@dataclass(frozen=True, slots=True)
class StopTestsConfig:
    """The tests at the stop: preload, the two sweeps, the null staircase."""

    #: pressurise the stop until the chambers are within this of the rails [Pa] or timeout
    preload_margin_pa: float = bounded(3.0e5, gt=0.0)
    preload_timeout_s: float = bounded(1.5, gt=0.0)
    #: sweep opening: beyond the widest underlap the service allows (critical lands only)
    sweep_opening: float = bounded(0.06, gt=0.0, le=1.0)
    #: the sweep towards the stop's release ends when the holding force falls to this [N]
    hold_force_n: float = bounded(300.0, gt=0.0)
    sweep_timeout_s: float = bounded(2.0, gt=0.0)
    #: null-flow staircase: commands inside the null region, in order (the rod-holding
    #: side first); each is held until the pressures settle or for at most step_timeout_s
    null_map_commands: tuple[float, ...] = (0.015, 0.01, 0.005, 0.002, 0.0, -0.002, -0.004)
    null_step_min_s: float = bounded(0.3, gt=0.0)
    null_step_timeout_s: float = bounded(3.0, gt=0.0)
    #: settled: the means of the last two windows of this many samples differ by less than
    #: settle_rate_pa_per_s times the window's length, in both chambers
    settle_window_samples: int = bounded(100, ge=2, le=10000)
    settle_rate_pa_per_s: float = bounded(3.0e4, gt=0.0)

    def __post_init__(self) -> None:
        if not self.null_map_commands or any(abs(u) >= self.sweep_opening
                                             for u in self.null_map_commands):
            raise ValueError("null_map_commands must be non-empty and inside +-sweep_opening")


@dataclass(frozen=True, slots=True)
class DecayConfig:
    """The decay tests at the null, free rod, and the moves between them."""

    #: pressure decay test: rod positions [m] (0 at mid-stroke), reached in closed loop
    decay_positions_m: tuple[float, ...] = (0.05, 0.0)
    reposition_gain_per_m: float = bounded(20.0, gt=0.0)
    reposition_max_opening: float = bounded(0.1, gt=0.0, le=1.0)
    reposition_tolerance_m: float = bounded(1.0e-3, gt=0.0)
    reposition_timeout_s: float = bounded(8.0, gt=0.0)
    #: settle in place (closed loop) before the valve is set to its null [s]
    decay_settle_s: float = bounded(0.3, ge=0.0)
    decay_time_s: float = bounded(0.6, gt=0.0)

    def __post_init__(self) -> None:
        if len(self.decay_positions_m) == 0:
            raise ValueError("decay_positions_m must name at least one position")


@dataclass(frozen=True, slots=True)
class GuardConfig:
    """What aborts any test (beside each test's own timeout)."""

    #: any test other than the approach and the repositioning aborts past this motion [m]
    max_test_motion_m: float = bounded(0.02, gt=0.0)
    #: readings outside these bands abort [Pa], [m] (beyond the model's position limit)
    pressure_min_pa: float = bounded(-5.0e5)
    pressure_max_pa: float = bounded(1.0e7, gt=0.0)
    position_margin_m: float = bounded(0.01, ge=0.0)


@dataclass(frozen=True, slots=True)
class AnalysisConfig:
    """The analysis's choices of samples and bins."""

    #: analysis: samples after a command change that the spool needs to settle
    spool_settle_samples: int = bounded(30, ge=0)
    #: analysis: bulk-modulus bins [Pa] and the fewest samples a bin needs
    bulk_bin_width_pa: float = bounded(5.0e5, gt=0.0)
    bulk_min_samples: int = bounded(15, ge=3)
    #: analysis: sweep samples this close to a rail [Pa] are left out (flow law regularised)
    rail_margin_pa: float = bounded(2.0e5, ge=0.0)
    #: analysis: sweep samples count while the compression flow (V dP/dt / beta nominal) is
    #: at least this share of the valve's flow (not at a valve-leakage balance)
    sweep_min_flow_share: float = bounded(0.3, gt=0.0, lt=1.0)


@dataclass(frozen=True, slots=True)
class StandstillConfig:
    """The standstill sequence: approach, bulk-modulus sweeps and null-flow staircase at an
    end stop, then pressure decay at the null at a few free rod positions."""

    accepts_flat_section_keys: ClassVar[bool] = True

    #: which end of stroke the tests use: +1 (extended, head side) or -1 (retracted)
    end_stop_side: int = bounded(1, ge=-1, le=1)
    #: velocity and pressure rates are slopes fitted over this many past samples
    rate_window_samples: int = bounded(20, ge=3, le=1000)
    approach: ApproachConfig = dataclasses.field(default_factory=ApproachConfig)
    stop: StopTestsConfig = dataclasses.field(default_factory=StopTestsConfig)
    decay: DecayConfig = dataclasses.field(default_factory=DecayConfig)
    guards: GuardConfig = dataclasses.field(default_factory=GuardConfig)
    analysis: AnalysisConfig = dataclasses.field(default_factory=AnalysisConfig)

    def __post_init__(self) -> None:
        if self.end_stop_side not in (-1, 1):
            raise ValueError("end_stop_side must be +1 or -1")

    def longest_s(self) -> float:
        """The longest the sequence can take: every test to its timeout [s]."""
        a, st, d = self.approach, self.stop, self.decay
        per_position = d.reposition_timeout_s + d.decay_settle_s + d.decay_time_s
        return (a.approach_timeout_s + st.preload_timeout_s + 2.0 * st.sweep_timeout_s
                + len(st.null_map_commands) * st.null_step_timeout_s
                + len(d.decay_positions_m) * per_position)
