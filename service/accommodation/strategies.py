"""The map from the catalogue's strategies (dbc/catalogue.py) to the modules that implement
them. ``Strategy.REPORT`` has none: the fault is reported, nothing is compensated."""

from collections.abc import Mapping
from types import MappingProxyType

from dbc.catalogue import CATALOGUE, Strategy
from dbc.messages import IsolatedFault
from service.accommodation.contamination import Contamination
from service.accommodation.leakage import Leakage
from service.accommodation.null_offset import NullOffset
from service.accommodation.position_drift import PositionDrift
from service.accommodation.pressure_bias import PressureBias
from service.accommodation.safe_stop import SafeStop
from service.accommodation.strategy import Compensation, MeasurementCompensation, Room

PRESSURE_BIAS = PressureBias()
POSITION_DRIFT = PositionDrift()

STRATEGIES: Mapping[Strategy, Compensation] = MappingProxyType({
    Strategy.LEAKAGE: Leakage(),
    Strategy.CONTAMINATION: Contamination(),
    Strategy.PRESSURE_BIAS: PRESSURE_BIAS,
    Strategy.POSITION_DRIFT: POSITION_DRIFT,
    Strategy.SAFE_STOP: SafeStop(),
    Strategy.NULL_OFFSET: NullOffset(),
})
"""The implementation of each strategy that compensates (all but REPORT)."""

#: what the correction of a reading does, by the corrected fault
CORRECTIONS: Mapping[Strategy, MeasurementCompensation] = MappingProxyType({
    Strategy.PRESSURE_BIAS: PRESSURE_BIAS,
    Strategy.POSITION_DRIFT: POSITION_DRIFT,
})

STRATEGY_OF: Mapping[IsolatedFault, Compensation] = MappingProxyType({
    f: STRATEGIES[s.strategy] for f, s in CATALOGUE.items() if s.strategy in STRATEGIES})
"""The strategy of each isolated fault that has one."""

CORRECTION_OF: Mapping[IsolatedFault, MeasurementCompensation] = MappingProxyType({
    f: CORRECTIONS[s.strategy] for f, s in CATALOGUE.items() if s.strategy in CORRECTIONS})
"""The reading correction of each fault corrected on the measurement."""

#: faults compensated in the controller: the estimates absorbed at detection are kept, the
#: compensation follows newer identifications and the batch LS can clear it
COMPONENT_FAULTS = frozenset(f for f, c in STRATEGY_OF.items() if c.room is Room.CONTROLLER)
