"""The fault catalogue: one :class:`FaultSpec` per fault the service can isolate
(``IsolatedFault``), the one place its facts are kept. Every table the service, the report
and the campaign use is derived from it (docs/architecture.md, "Adding a fault class").

A spec says:

- ``detected_class``: the class FAULT_STATUS reports for it;
- ``family``: the component family a second fault must differ in (the leakages are one
  family: the batch LS may name a second path of the same leak while its hypothesis
  settles; air and water are one fluid);
- ``size_unit``: the SI unit of FAULT_ESTIMATE's size, and how a report shows it
  (``display_unit``, ``display_scale``: shown value = size x scale);
- ``moves``: the model parameter the fault moves, if it is a parameter fault;
- ``held_in_model``: once isolated, the reconstructions hold it (its estimate leaves the
  healthy set and stays out): the sensor checks stand down beside it;
- ``strategy``: how the service accommodates it (the service maps each strategy to the
  module that implements it);
- ``draw``: how the randomized campaign injects it (None: not drawn).
"""

from dataclasses import dataclass
from enum import StrEnum
from types import MappingProxyType

from dbc.messages import DetectedClass, FaultKind, IsolatedFault, StandstillTest


class Family(StrEnum):
    """Component family of a fault (a second fault is one of another family)."""

    NONE = "none"
    LEAKAGE = "leakage"
    FLUID = "fluid"
    VALVE = "valve"
    SENSOR = "sensor"
    UNKNOWN = "unknown"


class Parameter(StrEnum):
    """The model parameter a parameter fault moves (what the batch LS identifies)."""

    LEAKAGE = "leakage"
    BULK_MODULUS = "bulk_modulus"
    FLOW_GAIN = "flow_gain"


class Strategy(StrEnum):
    """How an isolated fault is accommodated (docs/accommodation.md)."""

    #: reported only: no compensation (the robust control carries it)
    REPORT = "report"
    #: the held axis: nothing can carry it
    SAFE_STOP = "safe_stop"
    #: the leakage adapted on line in the controller (seed Theorem 2)
    LEAKAGE = "leakage"
    #: the bulk modulus's projection set moved (seed Theorem 3)
    CONTAMINATION = "contamination"
    #: the identified bias subtracted from the pressure reading
    PRESSURE_BIAS = "pressure_bias"
    #: the position reading corrected by an offset growing at the identified rate
    POSITION_DRIFT = "position_drift"
    #: the identified null offset added to the valve command
    NULL_OFFSET = "null_offset"


class DrawScale(StrEnum):
    """How a campaign draw's size becomes the simulator's magnitude (the sets are the
    service's config, read when the campaign draws)."""

    #: the size is the magnitude
    ABSOLUTE = "absolute"
    #: beta = the healthy set's lower bound x (1 - size)
    BELOW_BULK_MODULUS_SET = "below_bulk_modulus_set"
    #: beta = the healthy set's upper bound x (1 + size)
    ABOVE_BULK_MODULUS_SET = "above_bulk_modulus_set"
    #: flow-gain factor = the set's lower bound / nominal x (1 - size)
    BELOW_FLOW_GAIN_SET = "below_flow_gain_set"
    #: no magnitude (a stuck reading)
    NONE = "none"


@dataclass(frozen=True, slots=True)
class CampaignDraw:
    """How the campaign injects a class: the simulator's kind and the range its size is
    drawn from (log-uniform from about the healthy set's edge, or a few noise sigmas, to
    about 4x the size a catalogue scenario uses, capped where the physics ends)."""

    name: str
    kind: FaultKind
    low: float
    high: float
    signed: bool = False
    scale: DrawScale = DrawScale.ABSOLUTE


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """The facts about one isolated fault (see the module's docstring)."""

    fault: IsolatedFault
    detected_class: DetectedClass
    family: Family
    size_unit: str
    strategy: Strategy
    moves: Parameter | None = None
    held_in_model: bool = False
    draw: CampaignDraw | None = None
    display_unit: str | None = None
    display_scale: float = 1.0
    #: the active standstill test that confirms or refutes it (docs/fdi.md, "Active
    #: standstill tests"); NONE: its detector's evidence needs none (a frozen reading, a
    #: spool that does not follow), or no test at rest can see it
    test: StandstillTest = StandstillTest.NONE

    def display(self, size: float) -> str:
        """The size as a report shows it (e.g. "0.25 MPa")."""
        unit = self.size_unit if self.display_unit is None else self.display_unit
        return f"{size * self.display_scale:.4g} {unit}".strip()


_F, _C, _K, _T = IsolatedFault, DetectedClass, FaultKind, StandstillTest
_LEAK_UNIT = "m³/(s·Pa)"

#: the catalogue, in the campaign's draw order first (a run's seed picks its class by this
#: order), then the faults the campaign does not draw
SPECS: tuple[FaultSpec, ...] = (
    FaultSpec(_F.INTERNAL_LEAKAGE, _C.LEAKAGE, Family.LEAKAGE, _LEAK_UNIT, Strategy.LEAKAGE,
              Parameter.LEAKAGE, True,
              CampaignDraw("internal_leakage", _K.INTERNAL_LEAKAGE, 5e-13, 2e-11),
              test=_T.NULL_HOLD),
    FaultSpec(_F.EXTERNAL_LEAKAGE_1, _C.EXTERNAL_LEAKAGE, Family.LEAKAGE, _LEAK_UNIT,
              Strategy.REPORT, Parameter.LEAKAGE, True,
              CampaignDraw("external_leakage_1", _K.EXTERNAL_LEAKAGE_1, 2e-13, 1.2e-11),
              test=_T.NULL_HOLD),
    FaultSpec(_F.EXTERNAL_LEAKAGE_2, _C.EXTERNAL_LEAKAGE, Family.LEAKAGE, _LEAK_UNIT,
              Strategy.REPORT, Parameter.LEAKAGE, True,
              CampaignDraw("external_leakage_2", _K.EXTERNAL_LEAKAGE_2, 2e-13, 1.2e-11),
              test=_T.NULL_HOLD),
    FaultSpec(_F.CONTAMINATION_AIR, _C.CONTAMINATION, Family.FLUID, "Pa", Strategy.CONTAMINATION,
              Parameter.BULK_MODULUS, True,
              CampaignDraw("air", _K.BULK_MODULUS, 0.05, 0.8,
                           scale=DrawScale.BELOW_BULK_MODULUS_SET),
              display_unit="MPa", display_scale=1e-6, test=_T.PRESSURE_STEP),
    FaultSpec(_F.CONTAMINATION_WATER, _C.CONTAMINATION, Family.FLUID, "Pa",
              Strategy.CONTAMINATION, Parameter.BULK_MODULUS, True,
              CampaignDraw("water", _K.BULK_MODULUS, 0.05, 1.7,
                           scale=DrawScale.ABOVE_BULK_MODULUS_SET),
              display_unit="MPa", display_scale=1e-6, test=_T.PRESSURE_STEP),
    FaultSpec(_F.VALVE_GAIN_LOSS, _C.VALVE, Family.VALVE, "", Strategy.REPORT,
              Parameter.FLOW_GAIN, True,
              CampaignDraw("valve_gain", _K.VALVE_GAIN, 0.05, 0.8,
                           scale=DrawScale.BELOW_FLOW_GAIN_SET), test=_T.FLOW_STEP),
    FaultSpec(_F.P1_SENSOR_BIAS, _C.SENSOR, Family.SENSOR, "Pa", Strategy.PRESSURE_BIAS,
              draw=CampaignDraw("p1_bias", _K.P1_BIAS, 2e4, 8e5, signed=True),
              display_unit="MPa", display_scale=1e-6, test=_T.PRESSURE_CONSISTENCY),
    FaultSpec(_F.P2_SENSOR_BIAS, _C.SENSOR, Family.SENSOR, "Pa", Strategy.PRESSURE_BIAS,
              draw=CampaignDraw("p2_bias", _K.P2_BIAS, 2e4, 8e5, signed=True),
              display_unit="MPa", display_scale=1e-6, test=_T.PRESSURE_CONSISTENCY),
    FaultSpec(_F.POSITION_SENSOR_DRIFT, _C.SENSOR, Family.SENSOR, "m/s", Strategy.POSITION_DRIFT,
              draw=CampaignDraw("position_drift", _K.POSITION_DRIFT, 2e-4, 8e-3, signed=True),
              test=_T.STANDSTILL_VELOCITY),
    FaultSpec(_F.P1_SENSOR_STUCK, _C.SENSOR, Family.SENSOR, "", Strategy.REPORT,
              draw=CampaignDraw("p1_stuck", _K.P1_STUCK, 1.0, 1.0, scale=DrawScale.NONE)),
    FaultSpec(_F.VALVE_NULL_SHIFT, _C.VALVE, Family.VALVE, "", Strategy.NULL_OFFSET,
              draw=CampaignDraw("valve_null_shift", _K.VALVE_NULL_SHIFT, 0.01, 0.12, signed=True),
              display_unit="% of stroke", display_scale=100.0, test=_T.NULL_HOLD),
    FaultSpec(_F.NONE, _C.NONE, Family.NONE, "", Strategy.REPORT),
    FaultSpec(_F.P2_SENSOR_STUCK, _C.SENSOR, Family.SENSOR, "", Strategy.REPORT),
    FaultSpec(_F.POSITION_SENSOR_BIAS, _C.SENSOR, Family.SENSOR, "m", Strategy.REPORT),
    FaultSpec(_F.POSITION_SENSOR_STUCK, _C.SENSOR, Family.SENSOR, "", Strategy.REPORT),
    FaultSpec(_F.UNKNOWN, _C.UNKNOWN, Family.UNKNOWN, "", Strategy.SAFE_STOP),
    FaultSpec(_F.VALVE_SPOOL_FAULT, _C.VALVE, Family.VALVE, "", Strategy.SAFE_STOP),
)

CATALOGUE: MappingProxyType[IsolatedFault, FaultSpec] = MappingProxyType(
    {s.fault: s for s in SPECS})
"""The spec of each isolated fault."""

#: the campaign's classes, in draw order
CAMPAIGN_DRAWS: tuple[tuple[FaultSpec, CampaignDraw], ...] = tuple(
    (s, s.draw) for s in SPECS if s.draw is not None)


def spec_of(fault: IsolatedFault) -> FaultSpec:
    """The catalogue's spec of ``fault``."""
    return CATALOGUE[fault]


def faults_where(**facts: object) -> frozenset[IsolatedFault]:
    """The faults whose specs have all of ``facts`` (field name -> value), e.g.
    ``faults_where(moves=Parameter.LEAKAGE)``."""
    return frozenset(s.fault for s in SPECS
                     if all(getattr(s, name) == value for name, value in facts.items()))
