"""Fault accommodation (docs/accommodation.md is its specification): once a fault is
isolated, the compensation for its class, on top of the nominal ARC.

One method per fault class: :meth:`Accommodation._leakage` (seed Theorem 2),
:meth:`Accommodation._contamination` (Theorem 3, both directions), the sensor faults by
analytical redundancy (:meth:`Accommodation._pressure_bias`,
:meth:`Accommodation._position_drift`), and a safe stop for a fault beyond the tolerable
size or one never isolated. In between: the adaptation is held while a fault is detected
but not isolated, a cleared fault withdraws its compensation. The controller and the
monitor are driven through their methods only.
"""

import logging
from collections import deque
from typing import NamedTuple

import numpy as np

from dbc.messages import IsolatedFault
from service.arc import ArcController
from service.config import ServiceConfig
from service.device import Measurement
from service.fdi.decision import FdiStatus
from service.fdi.monitor import FaultMonitor
from service.model import ScaledModel
from service.trajectory import Trajectory

log = logging.getLogger(__name__)

COMPONENT_FAULTS = frozenset({IsolatedFault.INTERNAL_LEAKAGE, IsolatedFault.CONTAMINATION_AIR,
                              IsolatedFault.CONTAMINATION_WATER})
# members bound once: a class attribute lookup on an Enum costs ~0.1 us, this is per sample
_NONE = IsolatedFault.NONE
_UNISOLATED = IsolatedFault.UNKNOWN
_P1_BIAS, _P2_BIAS = IsolatedFault.P1_SENSOR_BIAS, IsolatedFault.P2_SENSOR_BIAS
_DRIFT = IsolatedFault.POSITION_SENSOR_DRIFT
_LEAK = IsolatedFault.INTERNAL_LEAKAGE
_AIR, _WATER = IsolatedFault.CONTAMINATION_AIR, IsolatedFault.CONTAMINATION_WATER


#: the reference-mark fixes a drift correction is fitted to (a weighted straight line:
#: offset and rate), the last ones: the fitted offset's variance falls as (4N - 2)/(N(N+1))
#: of one fix's, 0.52 at 6 (0.35 at 10), and a drift rate that changes biases a longer fit
MARK_FIT_PASSES = 6
#: one fix's error floor [m]: a position transducer's resolution (the pass's own error is
#: the rod's travel within the sample it fell in, uniform: variance travel^2 / 12)
MARK_FLOOR_M = 1e-6


class SensorCorrection(NamedTuple):
    """A faulty reading replaced by its estimate: for a pressure bias the identified bias
    [Pa]; for a position drift the offset built up [m] and its rate [m/s], refined since
    ``t_s``."""

    fault: IsolatedFault
    size: float
    rate: float
    t_s: float


class Accommodation:
    """The fault-compensating control of one pipeline."""

    def __init__(self, cfg: ServiceConfig, model: ScaledModel, trajectory: Trajectory,
                 arc: ArcController | None, monitor: FaultMonitor | None) -> None:
        self.cfg = cfg
        self.model = model
        self.trajectory = trajectory
        self.arc = arc
        self.monitor = monitor
        #: the isolated fault being compensated (None: none)
        self.active: IsolatedFault | None = None
        self.started_s: float | None = None
        #: the held position after a safe stop (None: following the trajectory)
        self.safe_stop_position_m: float | None = None
        self.correction: SensorCorrection | None = None
        self._theta_at_detection: np.ndarray | None = None
        self._hold_until_s = -1.0  # ARC adaptation held until then (a corrected transient)
        self._windows_seen = 0
        #: a second fault reported while the first is compensated (None: none)
        self.second: IsolatedFault | None = None
        #: a position correction reached its cap without an absolute reference: frozen
        self.correction_capped = False
        #: the hypothesis was withdrawn as unexplained: nothing is compensated any more
        self.withdrawn = False
        #: the last reference mark under a drift correction: when, and the offset then [m]
        self._anchor_s: float | None = None
        self._anchor_m = 0.0
        self.marks_seen = 0
        #: the mark fixes of the drift correction: (time, the reading's offset, its variance)
        self._mark_fixes: deque[tuple[float, float, float]] = deque(maxlen=MARK_FIT_PASSES)
        #: the last pass of the reference mark: (time, the reading's offset then [m])
        self.last_mark: tuple[float, float] | None = None
        self._last_raw_m: float | None = None
        self._baseline_ms: float | None = None  # healthy tracking, mean square [m^2]
        self._check_sum = 0.0
        self._check_n = 0
        self._checked = False

    # --- the measurement -------------------------------------------------------------------
    def corrected(self, t_s: float, m: Measurement) -> Measurement:
        """Sensor-fault accommodation: the faulty reading replaced by its estimate from
        analytical redundancy (identified bias or drift removed)."""
        mark = self.cfg.accommodation.reference_mark_m
        mark_offset = None
        mark_var = 0.0
        if mark is not None:
            if m.reference_mark and self._last_raw_m is not None:
                # the rod passed the mark during the last period, on average half a period
                # before this sample: the rod is now at the mark plus half the period's travel
                travel = m.position_m - self._last_raw_m
                mark_offset = m.position_m - (mark + 0.5 * travel)
                mark_var = travel * travel / 12.0 + MARK_FLOOR_M * MARK_FLOOR_M
                self.last_mark = (t_s, mark_offset)
            self._last_raw_m = m.position_m
        c = self.correction
        if c is None:
            return m
        if c.fault is _P1_BIAS or c.fault is _P2_BIAS:
            channel = 0 if c.fault is _P1_BIAS else 1
            # refined on what the observer bank still sees of the bias in the corrected
            # reading (a ramp keeps growing after its isolation), time constant 1 s
            left = self.monitor.bias_deviation(channel) if self.monitor is not None else None
            if left is not None:
                c = SensorCorrection(c.fault, c.size + left * (t_s - c.t_s), 0.0, t_s)
                self.correction = c
            if channel == 0:
                return Measurement(m.position_m, m.p1_pa - c.size, m.p2_pa, m.reference_mark)
            return Measurement(m.position_m, m.p1_pa, m.p2_pa - c.size, m.reference_mark)
        # position drift: the offset grows with the rate; both are refined on the velocity
        # inconsistency the corrected reading still shows (rate: time constant 2 s)
        size, rate = c.size, c.rate
        dt = t_s - c.t_s
        size += rate * dt
        dev = self.monitor.drift_rate() if self.monitor is not None else None
        if dev is not None:
            rate += dev * dt / 2.0
            size += 0.5 * dev * dt
        if mark_offset is not None:
            # the reading's offset is known absolutely. The rate is corrected by what the
            # offset moved away from the prediction since the last mark (docs/accommodation.md,
            # "Reference mark")
            # the fixes since the correction began, fitted by a weighted straight line
            # (each pass's error is independent; docs/accommodation.md, "Reference mark")
            self._mark_fixes.append((t_s, mark_offset, mark_var))
            fit = line_fit(self._mark_fixes, t_s)
            if fit is not None:
                size, rate = fit
            else:
                if self._anchor_s is not None and t_s - self._anchor_s > 0.5:
                    rate += (mark_offset - size) / (t_s - self._anchor_s)
                size = mark_offset
            self._anchor_s, self._anchor_m = t_s, size
            self.marks_seen += 1
        cap = self.cfg.accommodation.max_position_correction_m
        if abs(size - self._anchor_m) > cap and not self.correction_capped:
            # without an absolute reference the service cannot check its correction: the
            # position is known to within the correction applied. Beyond the limit the axis
            # is held and homing requested; the rate is still compensated, so the axis does
            # not walk on with the drift (docs/accommodation.md)
            self.correction_capped = True
            self.safe_stop(t_s, f"position correction beyond its {cap * 1e3:g} mm limit "
                           "without an absolute reference; homing required")
        self.correction = SensorCorrection(c.fault, size, rate, t_s)
        return Measurement(m.position_m - size, m.p1_pa, m.p2_pa, m.reference_mark)

    @property
    def position_uncertainty_m(self) -> float:
        """How far the corrected position may be off [m]: the position correction applied
        since the last absolute reference (a mark pass), 0 without a correction."""
        c = self.correction
        if c is None or c.fault is not _DRIFT:
            return 0.0
        return abs(c.size - self._anchor_m)

    def safe_stop(self, t_s: float, why: str) -> None:
        """Stop the trajectory and hold where it is (once)."""
        if self.safe_stop_position_m is None:
            self.safe_stop_position_m = self.trajectory.sample(t_s).position_m
            log.warning("safe stop at t=%.3f s: %s; holding x = %.4f m", t_s, why,
                        self.safe_stop_position_m)

    # --- per sample ------------------------------------------------------------------------
    def step(self, t_s: float, fault: FdiStatus, tracking_error_m: float = 0.0) -> None:
        """The reported fault status of this sample and the tracking error the service sees
        (reading minus reference): start, follow, check or withdraw."""
        acc, arc = self.cfg.accommodation, self.arc
        if not acc.enabled or arc is None:
            return
        # the transient of a corrected (or uncorrected) reading is not learnt from
        arc.hold_adaptation(t_s < self._hold_until_s)
        if self.withdrawn:  # held for good (see _unexplained)
            return
        if not fault.alarm:
            self._learn_baseline(tracking_error_m)
        if self.active is None:
            self._hold_adaptation(arc, fault)
        elif self.active not in COMPONENT_FAULTS and self._bias_cleared(t_s, arc):
            return
        if self._component_cleared(t_s, arc):
            return
        if arc.leakage_estimate_at_limit():
            self.safe_stop(t_s, "leakage estimate at the maximum tolerable size")
        if self.active is not None:
            if self._second_fault(t_s, fault, arc):
                return
            self._follow_identification(arc)
            self._check(t_s, tracking_error_m)
            return
        self._start(t_s, fault, arc)

    # --- the accommodation check, a second fault -------------------------------------------
    def _learn_baseline(self, error_m: float) -> None:
        """The healthy tracking (no alarm raised): mean square, first-order average."""
        acc = self.cfg.accommodation
        e2 = error_m * error_m
        if self._baseline_ms is None:
            self._baseline_ms = e2
        else:
            self._baseline_ms += (e2 - self._baseline_ms) * (self.cfg.runtime.period_s
                                                             / acc.check_baseline_tau_s)

    def _check(self, t_s: float, error_m: float) -> None:
        """Does the hypothesis explain the data? After the hand-over and ``check_settle_s``,
        the tracking over ``check_window_s`` is compared with the healthy tracking before
        the detection; worse than ``check_ratio`` times it (and above ``check_floor_m``):
        withdrawn, reported unexplained, held. (The residual side of the check is the
        monitor's watch: an alarm the compensated fault does not explain and no second
        fault accounts for ends as UNKNOWN, see :meth:`_second_fault`.)"""
        if self._checked or self.started_s is None or self.safe_stop_position_m is not None:
            return  # (held: no hypothesis is being used to control)
        acc = self.cfg.accommodation
        since = t_s - self.started_s - acc.ramp_s - acc.check_settle_s
        if since < 0.0:
            return
        if since < acc.check_window_s:
            self._check_sum += error_m * error_m
            self._check_n += 1
            return
        self._checked = True
        if self._check_n == 0:
            return
        if self.active is _DRIFT and self.marks_seen > 0:
            # the reference mark checks a drift correction absolutely at every pass (the
            # offset it measures against the one predicted): the tracking, which includes
            # the transient before the first mark, is not the test then
            log.info("accommodation check at t=%.3f s: drift correction verified by %d "
                     "reference mark passes", t_s, self.marks_seen)
            return
        rms = (self._check_sum / self._check_n) ** 0.5
        base = (self._baseline_ms or 0.0) ** 0.5
        limit = max(acc.check_ratio * base, acc.check_floor_m)
        if rms > limit:
            name = self.active.name if self.active is not None else "?"
            self._unexplained(t_s, f"tracking {rms * 1e3:.3g} mm RMS with {name} compensated, "
                              f"above {limit * 1e3:.3g} mm ({acc.check_ratio:g}x the "
                              f"{base * 1e3:.3g} mm before the detection)")
        else:
            log.info("accommodation check at t=%.3f s: tracking %.3g mm RMS within %.3g mm",
                     t_s, rms * 1e3, limit * 1e3)

    def _unexplained(self, t_s: float, why: str) -> None:
        """The hypothesis does not explain the data: its compensation withdrawn, the fault
        reported UNKNOWN, the adaptation held and the axis held where it is."""
        arc = self.arc
        assert arc is not None
        log.warning("accommodation withdrawn at t=%.3f s: %s", t_s, why)
        if arc.compensation is not None:
            arc.withdraw_compensation(self.cfg.accommodation.ramp_s)
        c = self.correction
        # a position correction is frozen, not dropped: dropping it would step the held axis
        # by all of it at once (the reading is still the faulty one)
        self.correction = (SensorCorrection(c.fault, c.size, 0.0, t_s)
                           if c is not None and c.fault is _DRIFT else None)
        if self.monitor is not None:
            self.monitor.unexplained(t_s)
            self.monitor.reset_residuals()
        self.active = None
        self.withdrawn = True
        self._hold_until_s = float("inf")
        arc.hold_adaptation(True)
        self.safe_stop(t_s, why)

    def _second_fault(self, t_s: float, fault: FdiStatus, arc: ArcController) -> bool:
        """While a fault is compensated the monitor keeps watching (service/fdi/decision.py):
        a second fault's detection holds the adaptation; its isolation starts its
        compensation where the first one leaves room (a sensor correction beside a
        component compensation, or the reverse), else it is reported only; an alarm nothing
        explains (UNKNOWN) withdraws the compensation (:meth:`_unexplained`). True: the
        compensation is gone."""
        iso = fault.isolated
        if iso is self.active or self.second is not None:
            return False
        if iso is _NONE:
            if fault.alarm:  # a second detection, not isolated yet: nothing is learnt
                arc.hold_adaptation(True)
            return False
        self.second = iso
        if iso is _UNISOLATED:
            self._unexplained(t_s, "an alarm the compensated fault does not explain")
            return True
        started = False
        if (iso is _P1_BIAS or iso is _P2_BIAS) and self.correction is None:
            started = self._pressure_bias(t_s, fault)
        elif iso is _DRIFT and self.correction is None:
            started = self._position_drift(t_s)
        elif iso is _LEAK and arc.compensation is None:
            started = self._leakage(t_s, fault, arc)
        elif (iso is _AIR or iso is _WATER) and arc.compensation is None:
            started = self._contamination(t_s, fault, arc)
        first = self.active.name if self.active is not None else "?"
        if started:
            log.warning("second fault %s at t=%.3f s: compensated alongside %s", iso.name, t_s,
                        first)
        else:
            # two compensations of one kind are beyond the single-fault design; the first
            # stays in force and the robust control carries the second (reported)
            log.warning("second fault %s at t=%.3f s beside %s: reported, not compensated",
                        iso.name, t_s, first)
        return False

    def _start(self, t_s: float, fault: FdiStatus, arc: ArcController) -> None:
        iso = fault.isolated
        if iso is _NONE:
            return
        if iso is _UNISOLATED:  # detected, still not isolated after the timeout
            self.safe_stop(t_s, "fault detected but not isolated within "
                           f"{self.cfg.fdi.decision.isolation_timeout_s:g} s")
            return
        if iso is _P1_BIAS or iso is _P2_BIAS:
            started = self._pressure_bias(t_s, fault)
        elif iso is _DRIFT:
            started = self._position_drift(t_s)
        elif iso is _LEAK:
            started = self._leakage(t_s, fault, arc)
        elif iso is _AIR or iso is _WATER:
            started = self._contamination(t_s, fault, arc)
        else:
            started = False
        if started:
            self.active = iso
            self.started_s = t_s

    # --- one method per fault class --------------------------------------------------------
    def _pressure_bias(self, t_s: float, fault: FdiStatus) -> bool:
        """The identified bias (the one-sample step) is subtracted from the reading for the
        controller and the detectors; the reconstructions restart."""
        self.correction = SensorCorrection(fault.isolated, fault.size, 0.0, t_s)
        if self.monitor is not None:  # the detectors see the corrected reading too
            self.monitor.reset_residuals()
            self.monitor.restart_drift_windows()
            self.monitor.watch_second(t_s)
        self._hold_until_s = t_s + self.cfg.accommodation.ramp_s
        return True

    def _position_drift(self, t_s: float) -> bool:
        """The reading corrected by an offset that grows with the identified rate."""
        if not self.cfg.accommodation.position_drift or self.monitor is None:
            return False
        drift = self.monitor.drift_estimate(t_s)
        if drift is None:
            return False
        rate, offset = drift  # offset: built up since the drift began (observer bank)
        if self.last_mark is not None:
            # the limit counts from the last absolute fix: the mark passed before isolation;
            # if the drift was already building then, the mark's offset is the better start
            # (absolute), the rate carrying it on to now
            t_mark, offset_mark = self.last_mark
            since = self.monitor.sensors.building_since_s
            if since is not None and since <= t_mark:
                offset = offset_mark + rate * (t_s - t_mark)
            self._anchor_s, self._anchor_m = self.last_mark
        cap = self.cfg.accommodation.max_position_correction_m
        if abs(offset - self._anchor_m) > cap:
            # applying the offset would move the axis by more than the limit at once, on a
            # reading the service cannot check: held where it is, homing requested, and only
            # the rate compensated (from here on the axis does not walk with the reading)
            self.correction_capped = True
            self.safe_stop(t_s, f"position drift offset {offset * 1e3:.3g} mm at isolation "
                           f"beyond the {cap * 1e3:g} mm correction limit; homing required")
            offset = 0.0
            self._anchor_m = 0.0
        self.correction = SensorCorrection(_DRIFT, offset, rate, t_s)
        self._mark_fixes.clear()
        self.monitor.restart_drift_windows()
        self.monitor.watch_second(t_s)
        self._hold_until_s = t_s + self.cfg.accommodation.ramp_s
        return True

    def _leakage(self, t_s: float, fault: FdiStatus, arc: ArcController) -> bool:
        """Seed Theorem 2: u_Ra with the leakage parameter adapted on line, the pressure
        estimates held at the batch-LS identification."""
        if self.monitor is None:
            return False
        acc = self.cfg.accommodation
        if fault.size > acc.max_internal_leakage_m3_per_s_pa:
            self.safe_stop(t_s, f"leakage {fault.size:.3g} beyond "
                           f"{acc.max_internal_leakage_m3_per_s_pa:.3g} m^3/(s Pa)")
        tb, tq = self.monitor.ident.healthy_pressure_parameters()
        beta = tb * self.model.beta_n
        theta0 = beta * fault.size / (self.model.beta_n * 1e-12)
        theta_max = beta * acc.max_internal_leakage_m3_per_s_pa / (self.model.beta_n * 1e-12)
        arc.start_leakage_compensation(theta0, theta_max, acc.ramp_s, (tb, tq),
                                       acc.identified_band, acc.leakage_adaptation_rate)
        return True

    def _contamination(self, t_s: float, fault: FdiStatus, arc: ArcController) -> bool:
        """Seed Theorem 3: the projection sets of theta_beta and theta_q moved outside the
        healthy ones (air below, water above), held at the identification."""
        acc = self.cfg.accommodation
        if fault.isolated is _WATER and not acc.compensate_water:
            return False  # reported only (config/service.yaml says why)
        b = self.cfg.model.bulk_modulus_pa
        f = acc.max_contamination_fraction
        if not b.min * (1.0 - f) <= fault.size <= b.max * (1.0 + f):
            self.safe_stop(t_s, f"bulk modulus {fault.size:.3g} Pa beyond the tolerable range")
        kq = self.monitor.est.flow_gain_factor if self.monitor is not None else 1.0
        arc.start_contamination_compensation(
            fault.isolated is _AIR, fault.size / self.model.beta_n, kq,
            acc.max_contamination_fraction, acc.ramp_s, acc.identified_band)
        return True

    # --- between detection and isolation, and after a fault is gone ------------------------
    def _hold_adaptation(self, arc: ArcController, fault: FdiStatus) -> None:
        """What the adaptation learns between detection and isolation is the unknown fault.
        A sensor fault, once isolated, rolls the estimates back to their values at detection
        (a component fault keeps them: they absorbed part of it)."""
        if fault.alarm and fault.isolated is _NONE:
            if self._theta_at_detection is None:
                self._theta_at_detection = arc.estimates()
            return
        if fault.isolated not in COMPONENT_FAULTS and self._theta_at_detection is not None:
            arc.restore_estimates(self._theta_at_detection)
        self._theta_at_detection = None

    def _bias_cleared(self, t_s: float, arc: ArcController) -> bool:
        """A corrected pressure bias that goes away shows as the opposite step on the same
        channel: withdraw the correction (estimates rolled back to before the step)."""
        mon, c = self.monitor, self.correction
        if mon is None or c is None or c.fault not in (_P1_BIAS, _P2_BIAS):
            return False
        if mon.jump_pending:
            if self._theta_at_detection is None:
                self._theta_at_detection = arc.estimates()
            arc.hold_adaptation(True)
            return False
        step = mon.last_jump
        assert self.started_s is not None
        cleared = (step is not None and step.fault is c.fault and step.t_s > self.started_s
                   and abs(step.size_pa + c.size) < 0.3 * abs(c.size))
        if self._theta_at_detection is not None:
            if cleared:
                arc.restore_estimates(self._theta_at_detection)
            self._theta_at_detection = None
        if not cleared:
            return False
        log.warning("%s bias cleared at t=%.3f s: correction withdrawn",
                    "P1" if c.fault is _P1_BIAS else "P2", t_s)
        self.correction = None
        self.active = None
        self._hold_until_s = t_s + self.cfg.accommodation.ramp_s
        mon.restart(t_s)
        mon.forget_last_jump()
        return True

    def _component_cleared(self, t_s: float, arc: ArcController) -> bool:
        """A compensated component fault the batch LS no longer supports: withdrawn."""
        mon = self.monitor
        if self.active is None or mon is None or self.active not in COMPONENT_FAULTS:
            return False
        if not mon.fault_cleared():
            return False
        log.warning("fault %s cleared at t=%.3f s: compensation withdrawn", self.active.name, t_s)
        arc.withdraw_compensation(self.cfg.accommodation.ramp_s)
        mon.restart(t_s)
        self.active = None
        return True

    def _follow_identification(self, arc: ArcController) -> None:
        """A compensated component fault: the held estimates follow newer identifications."""
        if self.active not in COMPONENT_FAULTS or self.monitor is None:
            return
        e = self.monitor.est
        if e.accepted_windows != self._windows_seen:  # a newer identification
            self._windows_seen = e.accepted_windows
            tb = e.bulk_modulus_pa / self.model.beta_n
            arc.track_identified(tb, tb * e.flow_gain_factor,
                                 self.cfg.fdi.bls.hop_s / self.cfg.accommodation.identified_tau_s)


def line_fit(fixes: "deque[tuple[float, float, float]]", t_s: float) -> tuple[float, float] | None:
    """(value at ``t_s``, slope) of the straight line through ``fixes`` (time, value,
    variance), weighted by the inverse variances; None with fewer than two."""
    if len(fixes) < 2:
        return None
    t, y, var = np.array(fixes).T
    slope, value = np.polyfit(t - t_s, y, 1, w=1.0 / np.sqrt(var))
    return float(value), float(slope)
