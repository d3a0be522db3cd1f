"""The supply pressure the service's models use, and the set it is known to lie in
(docs/fdi.md, "Supply pressure").

With a supply transducer (SUPPLY_DATA) the models use its latest reading. The residual
thresholds, which compare with the instantaneous pressures, bound the reading's error: the
pump ripple the true supply has now and the one the reading may have caught (twice
``realism.supply_ripple_pa``) and four standard deviations of the transducer's noise at the
largest noise scale. The batch-LS estimates need no bias bound for it: that error has no
systematic part (a zero-mean noise and ripple, averaged over a window like the chamber
sensors' noise). Without a transducer (no reading for ``runtime.supply_timeout_s``) the
models use the datasheet set point, and thresholds and estimates bound the whole set: the
set point anywhere in ``realism.supply_pressure_pa``, the ripple, and a droop proportional
to the flow drawn, up to ``realism.supply_droop_at_rated_flow_pa`` at the rated flow.
"""

import logging
import math
from dataclasses import dataclass
from typing import NamedTuple

from service.config import ServiceConfig

log = logging.getLogger(__name__)


class SupplyInForce(NamedTuple):
    """What the models use now: the supply pressure [Pa], the interval the true one lies
    in apart from droop [Pa], the droop per unit of flow drawn [Pa per m^3/s] (0 when the
    pressure is measured: the reading contains it), whether it is measured, and the
    largest systematic offset of the pressure used from the true one [Pa] (what the
    batch-LS bias bounds cover)."""

    pressure_pa: float
    low_pa: float
    high_pa: float
    droop_pa_per_m3_per_s: float
    measured: bool
    offset_pa: float


@dataclass(frozen=True, slots=True)
class SupplySet:
    """The supply's set from the service's config."""

    nominal_pa: float
    set_point_min_pa: float
    set_point_max_pa: float
    ripple_pa: float
    droop_pa_per_m3_per_s: float
    droop_at_rated_flow_pa: float
    reading_error_pa: float

    @classmethod
    def of(cls, cfg: ServiceConfig) -> "SupplySet":
        m, r = cfg.model, cfg.realism
        rated_flow = m.flow_gain_m3_per_s_sqrt_pa.nominal * math.sqrt(m.rated_pressure_drop_pa)
        ripple = r.supply_ripple_pa.max
        noise = r.pressure_noise_std_pa * r.noise_scale.max
        return cls(m.supply_pressure_pa, min(r.supply_pressure_pa.min, m.supply_pressure_pa),
                   max(r.supply_pressure_pa.max, m.supply_pressure_pa), ripple,
                   r.supply_droop_at_rated_flow_pa.max / rated_flow,
                   r.supply_droop_at_rated_flow_pa.max, 2.0 * ripple + 4.0 * noise)

    def unmeasured(self) -> SupplyInForce:
        """No reading: the datasheet set point, the whole set bounded."""
        offset = max(self.set_point_max_pa - self.nominal_pa,
                     self.nominal_pa - self.set_point_min_pa)
        return SupplyInForce(self.nominal_pa, self.set_point_min_pa - self.ripple_pa,
                             self.set_point_max_pa + self.ripple_pa, self.droop_pa_per_m3_per_s,
                             False, offset)

    def measured(self, reading_pa: float) -> SupplyInForce:
        """A reading: used as it is, its error bounded."""
        e = self.reading_error_pa
        return SupplyInForce(reading_pa, reading_pa - e, reading_pa + e, 0.0, True, 0.0)

    def plausible(self, reading_pa: float) -> bool:
        """A reading the set allows (beyond it by more than half the set point's span the
        transducer is taken to be wrong, and the set is used instead)."""
        span = 0.5 * (self.set_point_max_pa - self.set_point_min_pa) + self.reading_error_pa
        # the flow through a fully open land is at most sqrt(2) x the rated one (the whole
        # supply across it instead of the rated drop): 1.5 x the rated droop covers it
        droop = 1.5 * self.droop_at_rated_flow_pa
        return (self.set_point_min_pa - droop - span <= reading_pa
                <= self.set_point_max_pa + span)


class SupplyReadings:
    """The supply readings as the models take them (:class:`service.pipeline.Pipeline`): the
    latest plausible one until none came for ``timeout_s``, then the set bounded; what is in
    force now (``in_force``)."""

    __slots__ = ("_implausible", "in_force", "read_s", "set", "timeout_s")

    def __init__(self, supply_set: SupplySet, timeout_s: float) -> None:
        self.set = supply_set
        self.timeout_s = timeout_s
        #: service time of the last reading used (None: not measured)
        self.read_s: float | None = None
        self._implausible = False
        self.in_force = supply_set.unmeasured()

    def reading(self, t_s: float, supply_pa: float) -> SupplyInForce | None:
        """A reading at service time ``t_s``: what it puts in force (None: a reading the
        set does not allow, not used; warned once per run of them)."""
        if not self.set.plausible(supply_pa):
            if not self._implausible:
                log.warning("supply reading %.4g Pa outside the supply set at t=%.3f s: not "
                            "used", supply_pa, t_s)
                self._implausible = True
            return None
        self._implausible = False
        if self.read_s is None:
            log.info("supply pressure measured from t=%.3f s", t_s)
        self.read_s = t_s
        return self.set.measured(supply_pa)

    def timed_out(self) -> SupplyInForce:
        """No reading for ``timeout_s`` (the caller checks ``read_s``): the set bounded."""
        log.warning("no supply reading since t=%.3f s: the supply set is bounded instead",
                    self.read_s)
        self.read_s = None
        return self.set.unmeasured()
