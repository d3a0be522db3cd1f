"""What every accommodation strategy is: where it acts, and how it starts. The map from the
catalogue's strategies to their modules is ``service/accommodation/strategies.py``."""

from enum import Enum
from typing import TYPE_CHECKING, NamedTuple, Protocol

from dbc.messages import IsolatedFault
from service.device import Measurement
from service.fdi.decision import FdiStatus

if TYPE_CHECKING:
    from service.accommodation.core import Accommodation


class Room(Enum):
    """Where a strategy acts: one compensation of each at a time (a second fault is
    compensated only where the first one leaves room)."""

    #: a faulty reading replaced by its estimate (Accommodation.correction)
    MEASUREMENT = "measurement"
    #: the controller's fault compensation (ArcController.compensation): the estimates it
    #: absorbed at detection are kept, and the batch LS can clear it
    CONTROLLER = "controller"
    #: an offset added to the valve command (Accommodation.command_offset)
    COMMAND = "command"
    #: nothing to compensate with: the axis is held
    NONE = "none"


class SensorCorrection(NamedTuple):
    """A faulty reading replaced by its estimate: for a pressure bias the identified bias
    [Pa]; for a position drift the offset built up [m] and its rate [m/s], refined since
    ``t_s``."""

    fault: IsolatedFault
    size: float
    rate: float
    t_s: float


class Compensation(Protocol):
    """One accommodation strategy (stateless: its state lives on the Accommodation)."""

    room: Room

    def start(self, acc: "Accommodation", t_s: float, fault: FdiStatus) -> bool:
        """Start compensating ``fault`` (isolated at ``t_s``); False: not started."""
        ...


class MeasurementCompensation(Compensation, Protocol):
    """A strategy that corrects a reading, every sample."""

    def correct(self, acc: "Accommodation", t_s: float, m: Measurement,
                c: SensorCorrection) -> Measurement:
        """The reading ``m`` with the correction ``c`` applied (and ``c`` refined)."""
        ...
