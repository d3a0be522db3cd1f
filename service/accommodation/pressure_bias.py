"""Pressure-bias accommodation by analytical redundancy: the identified bias (the
one-sample step) is subtracted from the reading for the controller and the detectors, and
withdrawn when the opposite step shows the bias gone (docs/accommodation.md)."""

import logging
from typing import TYPE_CHECKING

from dbc.messages import IsolatedFault
from service.accommodation.strategy import Room, SensorCorrection
from service.arc import ArcController
from service.device import Measurement
from service.fdi.decision import FdiStatus

if TYPE_CHECKING:
    from service.accommodation.core import Accommodation

log = logging.getLogger(__name__)

_P1_BIAS = IsolatedFault.P1_SENSOR_BIAS
#: a step back on the corrected channel clears the bias when what is left of the bias
#: after it is below this share of the correction
CLEARED_SHARE = 0.3


class PressureBias:
    """The identified bias subtracted from the faulty channel's reading."""

    room = Room.MEASUREMENT

    def start(self, acc: "Accommodation", t_s: float, fault: FdiStatus) -> bool:
        """The correction in force; the reconstructions restart on the corrected reading."""
        acc.correction = SensorCorrection(fault.isolated, fault.size, 0.0, t_s)
        if acc.monitor is not None:  # the detectors see the corrected reading too
            acc.monitor.reset_residuals()
            acc.monitor.restart_drift_windows()
            acc.monitor.watch_second(t_s)
        acc.hold_adaptation_until(t_s + acc.cfg.accommodation.ramp_s)
        return True

    def correct(self, acc: "Accommodation", t_s: float, m: Measurement,
                c: SensorCorrection) -> Measurement:
        """The bias removed, refined on what the observer bank still sees of it in the
        corrected reading (a ramp keeps growing after its isolation), time constant 1 s."""
        channel = 0 if c.fault is _P1_BIAS else 1
        left = acc.monitor.bias_deviation(channel) if acc.monitor is not None else None
        if left is not None:
            c = SensorCorrection(c.fault, c.size + left * (t_s - c.t_s), 0.0, t_s)
            acc.correction = c
        if channel == 0:
            return Measurement(m.position_m, m.p1_pa - c.size, m.p2_pa, m.reference_mark)
        return Measurement(m.position_m, m.p1_pa, m.p2_pa - c.size, m.reference_mark)

    def cleared(self, acc: "Accommodation", t_s: float, arc: ArcController) -> bool:
        """A corrected bias that goes away shows as the opposite step on the same channel:
        the correction withdrawn (the estimates rolled back to before the step)."""
        mon, c = acc.monitor, acc.correction
        if mon is None or c is None:
            return False
        if mon.jump_pending:
            acc.remember_estimates(arc)
            arc.hold_adaptation(True)
            return False
        step = mon.last_jump
        assert acc.started_s is not None
        cleared = (step is not None and step.fault is c.fault and step.t_s > acc.started_s
                   and abs(step.size_pa + c.size) < CLEARED_SHARE * abs(c.size))
        acc.restore_remembered(arc, restore=cleared)
        if not cleared:
            return False
        log.warning("%s bias cleared at t=%.3f s: correction withdrawn",
                    "P1" if c.fault is _P1_BIAS else "P2", t_s)
        acc.correction = None
        acc.active = None
        acc.hold_adaptation_until(t_s + acc.cfg.accommodation.ramp_s)
        mon.restart(t_s)
        mon.forget_last_jump()
        return True
