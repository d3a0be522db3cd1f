"""Position-drift accommodation by analytical redundancy: the reading corrected by an
offset that grows with the identified rate, both refined on the velocity inconsistency the
corrected reading still shows, and fixed absolutely at each reference-mark pass
(docs/accommodation.md, "Position drift", "Reference mark")."""

from typing import TYPE_CHECKING

from dbc.messages import IsolatedFault
from service.accommodation.reference_mark import line_fit
from service.accommodation.strategy import Room, SensorCorrection
from service.device import Measurement
from service.fdi.decision import FdiStatus

if TYPE_CHECKING:
    from service.accommodation.core import Accommodation

_DRIFT = IsolatedFault.POSITION_SENSOR_DRIFT
#: a mark pass this long after the previous anchor corrects the rate (shorter: the offset's
#: noise over the interval would dominate the rate)
RATE_FROM_MARK_MIN_S = 0.5


class PositionDrift:
    """The drifting reading corrected (off unless ``accommodation.position_drift``)."""

    room = Room.MEASUREMENT

    def start(self, acc: "Accommodation", t_s: float, fault: FdiStatus) -> bool:
        monitor = acc.monitor
        if not acc.cfg.accommodation.position_drift or monitor is None:
            return False
        drift = monitor.drift_estimate(t_s)
        if drift is None:
            return False
        rate, offset = drift  # offset: built up since the drift began (observer bank)
        marks = acc.marks
        if marks.last_pass is not None:
            # the limit counts from the last absolute fix: the mark passed before isolation;
            # if the drift was already building then, the mark's offset is the better start
            # (absolute), the rate carrying it on to now
            t_mark, offset_mark = marks.last_pass
            since = monitor.sensors.building_since_s
            if since is not None and since <= t_mark:
                offset = offset_mark + rate * (t_s - t_mark)
            marks.anchor_s, marks.anchor_m = marks.last_pass
        cap = acc.cfg.accommodation.max_position_correction_m
        if abs(offset - marks.anchor_m) > cap:
            # applying the offset would move the axis by more than the limit at once, on a
            # reading the service cannot check: held where it is, homing requested, and only
            # the rate compensated (from here on the axis does not walk with the reading)
            acc.correction_capped = True
            acc.safe_stop(t_s, f"position drift offset {offset * 1e3:.3g} mm at isolation "
                          f"beyond the {cap * 1e3:g} mm correction limit; homing required")
            offset = 0.0
            marks.anchor_m = 0.0
        acc.correction = SensorCorrection(_DRIFT, offset, rate, t_s)
        marks.fixes.clear()
        monitor.restart_drift_windows()
        monitor.watch_second(t_s)
        acc.hold_adaptation_until(t_s + acc.cfg.accommodation.ramp_s)
        return True

    def correct(self, acc: "Accommodation", t_s: float, m: Measurement,
                c: SensorCorrection) -> Measurement:
        """The offset grows with the rate; both are refined on the velocity inconsistency
        the corrected reading still shows (rate: time constant 2 s), and fitted to the
        mark's fixes when it passes."""
        size, rate = c.size, c.rate
        dt = t_s - c.t_s
        size += rate * dt
        dev = acc.monitor.drift_rate() if acc.monitor is not None else None
        if dev is not None:
            rate += dev * dt / 2.0
            size += 0.5 * dev * dt
        marks = acc.marks
        if marks.fix is not None:
            # the reading's offset is known absolutely: the fixes since the correction
            # began, fitted by a weighted straight line (each pass's error is independent)
            mark_offset, mark_var = marks.fix
            marks.fixes.append((t_s, mark_offset, mark_var))
            fit = line_fit(marks.fixes, t_s)
            if fit is not None:
                size, rate = fit
            else:
                if marks.anchor_s is not None and t_s - marks.anchor_s > RATE_FROM_MARK_MIN_S:
                    rate += (mark_offset - size) / (t_s - marks.anchor_s)
                size = mark_offset
            marks.anchor_s, marks.anchor_m = t_s, size
            marks.seen += 1
        cap = acc.cfg.accommodation.max_position_correction_m
        if abs(size - marks.anchor_m) > cap and not acc.correction_capped:
            # without an absolute reference the service cannot check its correction: the
            # position is known to within the correction applied. Beyond the limit the axis
            # is held and homing requested; the rate is still compensated, so the axis does
            # not walk on with the drift (docs/accommodation.md)
            acc.correction_capped = True
            acc.safe_stop(t_s, f"position correction beyond its {cap * 1e3:g} mm limit "
                          "without an absolute reference; homing required")
        acc.correction = SensorCorrection(c.fault, size, rate, t_s)
        return Measurement(m.position_m - size, m.p1_pa, m.p2_pa, m.reference_mark)
