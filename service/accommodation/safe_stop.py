"""The safe stop as a strategy: a fault nothing can carry (a spool that does not follow,
a detection never isolated) holds the axis where it is."""

from typing import TYPE_CHECKING

from dbc.messages import IsolatedFault
from service.accommodation.strategy import Room
from service.fdi.decision import FdiStatus

if TYPE_CHECKING:
    from service.accommodation.core import Accommodation


class SafeStop:
    """The trajectory stopped and the axis held (nothing is compensated)."""

    room = Room.NONE

    def start(self, acc: "Accommodation", t_s: float, fault: FdiStatus) -> bool:
        if fault.isolated is IsolatedFault.UNKNOWN:  # detected, not isolated in time
            why = f"fault detected but not isolated within {acc.cfg.fdi.decision.isolation_timeout_s:g} s"
        else:
            why = f"{fault.isolated.name}: no compensation can carry it"
        acc.safe_stop(t_s, why)
        return False
