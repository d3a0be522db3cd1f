"""Valve-null-shift accommodation: the identified null offset added to the valve command,
so the lands open about the moved null as the controller and the monitor's model expect
(docs/accommodation.md, "Valve null shift"). The controller and the detectors keep seeing
the command about the model's null; only the command sent to the valve carries the offset."""

from typing import TYPE_CHECKING

from service.accommodation.strategy import Room
from service.fdi.decision import FdiStatus

if TYPE_CHECKING:
    from service.accommodation.core import Accommodation


class NullOffset:
    """The command offset by the identified null."""

    room = Room.COMMAND

    def start(self, acc: "Accommodation", t_s: float, fault: FdiStatus) -> bool:
        acc.command_offset = fault.size
        if acc.monitor is not None:  # the rest windows see the compensated command from now
            acc.monitor.null_shift.restart()
            acc.monitor.reset_residuals()
            acc.monitor.watch_second(t_s)
        acc.hold_adaptation_until(t_s + acc.cfg.accommodation.ramp_s)
        return True
