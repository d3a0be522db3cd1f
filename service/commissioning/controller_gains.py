"""The ARC's gains designed for an identified axis (docs/controller_gains.md).

The margins rule of docs/controller.md ("Margins") applied to the identified spool and
sensor sets instead of the realism set's corners. The rule, in the loop's own dynamics:

- the pressure loop's effective gain near crossover is ``w_p = k3s + k1 + k2s / theta1``;
- in series with it are the dynamics the ARC's model does not hold: the spool (second
  order, ``w_v``, ``zeta``), the pressure transducers' lag ``tau_s`` and the transport
  delay ``T`` (one bus period); their phase lag at ``w`` is
  ``phi(w) = atan2(2 zeta w / w_v, 1 - (w / w_v)^2) + atan(w tau_s) + w T``;
- the current gains were verified over the config's set (none of its 64 corners limit
  cycles): the worst ``phi`` over that set's corners at the current ``w_p`` is the phase
  the loop is known to tolerate, ``phi_budget``;
- the equal-phase ``w_p`` is the largest whose worst ``phi`` over the identified set's
  corners is ``phi_budget`` (``phi`` rises with ``w``: bisection); k1 and k2s are scaled
  together to reach it, divided by GAIN_MARGIN; k3s and w3 are kept;
- the prediction horizon adds the lead the current gains are verified with at their
  crossover, ``w_p T_p`` (0.79 rad shipped), no more: ``T_p = w_p,current T_p,current / w_p``.

Designing for the config's own set returns k1, k2s over GAIN_MARGIN of the current ones
(equal phase: scale 1 before the margin) and the current lead (T_p 4.3 ms): the rule is the one the
shipped gains satisfy, expressed in the loop's dynamics, not a fit to the reference sine.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

from service.commissioning.identify import Valve
from service.config import ArcConfig, Bounds, ModelConfig, RealismConfig

#: the bisection's relative resolution on the loop frequency [-]: 1e-6 of it is far below
#: any gain difference the loop could show
FREQUENCY_TOLERANCE = 1.0e-6

#: the designed loop frequency is kept below this fraction of the slowest spool of the
#: set [-]: ``phi`` is taken on the spool's low-frequency side, where its phase rises
#: monotonically; at the spool's own frequency the second-order lag is already pi/2
MAX_SPOOL_FRACTION = 0.95

#: the designed k1, k2s are the equal-phase ones over this [-]: the shipped gains' measured
#: distance to their first limit cycle over the config's set (60/30 none of 64 corners,
#: 70/35 one: docs/controller.md, "Margins"); the phase model is first order, and measured
#: on the identified datasheet sets the equal-phase gains are themselves 1.04-1.14 past the
#: first limit cycle (docs/controller_gains.md), so the margin is needed, not a reserve
GAIN_MARGIN = 1.15


@dataclass(frozen=True, slots=True)
class LoopSets:
    """The unmodelled dynamics in series with the pressure loop, each as a set."""

    valve_natural_frequency_rad_per_s: Bounds
    valve_damping_ratio: Bounds
    pressure_sensor_lag_s: Bounds
    transport_delay_s: float


@dataclass(frozen=True, slots=True)
class GainDesign:
    """Designed ARC gains and the margin they keep."""

    k1_per_s: float
    k2s: float
    k3s: float
    prediction_horizon_s: float
    #: k1 and k2s over the current ones
    scale: float
    loop_frequency_rad_per_s: float
    current_loop_frequency_rad_per_s: float
    #: the worst phase lag the current gains are verified for (over the config's set)
    phase_budget_rad: float
    #: the worst phase lag of the designed loop over the identified set (below the budget)
    worst_phase_rad: float
    #: (w_v, zeta, tau_s) of the identified set's corner of that worst lag
    worst_corner: tuple[float, float, float]
    reason: str
    #: the equal-phase k1, k2s over the designed ones
    gain_margin: float = GAIN_MARGIN

    def partial_config(self) -> dict[str, Any]:
        """The service config entries an axis profile carries (merged over the config)."""
        return {"arc": {"k1_per_s": self.k1_per_s, "k2s": self.k2s, "k3s": self.k3s,
                        "prediction_horizon_s": self.prediction_horizon_s}}


def mass_scaled(model: ModelConfig, pressure_scale_pa: float) -> float:
    """theta1 = m / (A1 S_c) at the nominal mass [bar s^2/m] (docs/controller.md, M1)."""
    return model.mass_kg.nominal / (model.area_head_m2 * pressure_scale_pa)


def loop_frequency_rad_per_s(k1_per_s: float, k2s: float, k3s: float, theta1: float) -> float:
    """The pressure loop's effective gain near crossover, w_p = k3s + k1 + k2s / theta1."""
    return k3s + k1_per_s + k2s / theta1


def phase_lag_rad(frequency_rad_per_s: float, valve_rad_per_s: float, damping: float,
                  sensor_lag_s: float, transport_delay_s: float) -> float:
    """Phase lag of spool, transducer lag and transport delay at one frequency [rad]."""
    ratio = frequency_rad_per_s / valve_rad_per_s
    spool = math.atan2(2.0 * damping * ratio, 1.0 - ratio * ratio)
    return (spool + math.atan(frequency_rad_per_s * sensor_lag_s)
            + frequency_rad_per_s * transport_delay_s)


def corners(sets: LoopSets) -> list[tuple[float, float, float]]:
    """The (w_v, zeta, tau_s) corners of the sets."""
    w, z, lag = (sets.valve_natural_frequency_rad_per_s, sets.valve_damping_ratio,
                 sets.pressure_sensor_lag_s)
    return list(itertools.product((w.min, w.max), (z.min, z.max), (lag.min, lag.max)))


def worst_phase(frequency_rad_per_s: float, sets: LoopSets
                ) -> tuple[float, tuple[float, float, float]]:
    """The largest phase lag over the sets' corners at one frequency, and its corner."""
    lags = [(phase_lag_rad(frequency_rad_per_s, w, z, lag, sets.transport_delay_s), (w, z, lag))
            for w, z, lag in corners(sets)]
    return max(lags, key=lambda item: item[0])


def frequency_for_phase(budget_rad: float, sets: LoopSets) -> float:
    """The largest w (below MAX_SPOOL_FRACTION of the slowest spool) whose worst phase lag
    over the sets is at most ``budget_rad`` (bisection: the lag rises with w there)."""
    low, high = 0.0, MAX_SPOOL_FRACTION * sets.valve_natural_frequency_rad_per_s.min
    if worst_phase(high, sets)[0] <= budget_rad:
        return high
    while high - low > FREQUENCY_TOLERANCE * high:
        middle = 0.5 * (low + high)
        if worst_phase(middle, sets)[0] <= budget_rad:
            low = middle
        else:
            high = middle
    return low


def prediction_horizon_s(lead_rad: float, loop_frequency: float, transport_delay_s: float) -> float:
    """T_p giving the prediction's lead ``lead_rad`` at the loop frequency, at least the
    transport delay (the prediction extrapolates the model with the command as flow at once:
    its error grows with the lead, so the verified lead is kept, not the lags matched)."""
    return max(lead_rad / loop_frequency, transport_delay_s)


def config_sets(realism: RealismConfig, transport_delay_s: float) -> LoopSets:
    """The config's sets: what the current gains were verified over."""
    return LoopSets(realism.valve_natural_frequency_rad_per_s, realism.valve_damping_ratio,
                    realism.pressure_sensor_lag_s, transport_delay_s)


def identified_sets(valve: Valve, realism: RealismConfig, transport_delay_s: float,
                    sensor_lag_s: Bounds | None = None) -> LoopSets:
    """The identified valve's sets (``Parameter.bounds``: its estimate +- the commissioning's
    set half-width), the sensor lag's if known, else the config's."""
    def as_bounds(lo_hi: tuple[float, float], value: float) -> Bounds:
        return Bounds(value, lo_hi[0], lo_hi[1])
    w, z = valve.natural_frequency_rad_per_s, valve.damping_ratio
    lag = sensor_lag_s if sensor_lag_s is not None else realism.pressure_sensor_lag_s
    return LoopSets(as_bounds(w.bounds(), w.value), as_bounds(z.bounds(), z.value), lag,
                    transport_delay_s)


def design_gains(identified: LoopSets, verified: LoopSets, model: ModelConfig,
                 arc: ArcConfig, gain_margin: float = GAIN_MARGIN) -> GainDesign:
    """The ARC gains for the identified sets by the margins rule (module docstring):
    the phase lag the current gains tolerate over ``verified`` kept over ``identified``
    (``gain_margin`` 1: the equal-phase gains, for the check of the margin itself)."""
    theta1 = mass_scaled(model, arc.pressure_scale_pa)
    current = loop_frequency_rad_per_s(arc.k1_per_s, arc.k2s, arc.k3s, theta1)
    budget, verified_corner = worst_phase(current, verified)
    equal_phase = frequency_for_phase(budget, identified)
    outer = arc.k1_per_s + arc.k2s / theta1
    scale = max(equal_phase - arc.k3s, 0.0) / outer / gain_margin
    designed = loop_frequency_rad_per_s(arc.k1_per_s * scale, arc.k2s * scale, arc.k3s, theta1)
    worst, corner = worst_phase(designed, identified)
    lead = current * arc.prediction_horizon_s
    reason = (f"the current gains' worst phase lag {budget:.3f} rad at w_p {current:.0f} rad/s "
              f"(config set corner w_v {verified_corner[0]:.0f}, zeta {verified_corner[1]:.2f}, "
              f"lag {verified_corner[2] * 1e3:.1f} ms) is reached at w_p {equal_phase:.0f} rad/s "
              f"over the identified set; k1, k2s x{scale:.2f} (/{gain_margin:.2f} margin), k3s kept: "
              f"w_p {designed:.0f} rad/s, worst lag {worst:.3f} rad at w_v {corner[0]:.0f}, zeta "
              f"{corner[1]:.2f}, lag {corner[2] * 1e3:.1f} ms; prediction lead {lead:.2f} rad kept")
    return GainDesign(arc.k1_per_s * scale, arc.k2s * scale, arc.k3s,
                      prediction_horizon_s(lead, designed, identified.transport_delay_s), scale,
                      designed, current, budget, worst, corner, reason, gain_margin)


def design_for_valve(valve: Valve, realism: RealismConfig, model: ModelConfig, arc: ArcConfig,
                     transport_delay_s: float, sensor_lag_s: Bounds | None = None,
                     gain_margin: float = GAIN_MARGIN) -> GainDesign:
    """:func:`design_gains` for a valve of ``identify_valve``, the current gains verified over
    the config's realism sets; the sensor lag the config's set unless known."""
    return design_gains(identified_sets(valve, realism, transport_delay_s, sensor_lag_s),
                        config_sets(realism, transport_delay_s), model, arc, gain_margin)
