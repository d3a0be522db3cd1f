"""The accommodation every strategy shares: start the isolated fault's strategy (from the
catalogue), hold the adaptation between detection and isolation, a second fault, the
accommodation check, the withdrawal of a cleared or unexplained hypothesis, the safe stop
(docs/accommodation.md). The controller and the monitor are driven through their methods
only."""

import logging

import numpy as np

from dbc.messages import IsolatedFault
from service.accommodation.check import TrackingCheck
from service.accommodation.reference_mark import ReferenceMark
from service.accommodation.strategies import (
    COMPONENT_FAULTS,
    CORRECTION_OF,
    PRESSURE_BIAS,
    STRATEGY_OF,
)
from service.accommodation.strategy import Compensation, Room, SensorCorrection
from service.arc import ArcController
from service.config import ServiceConfig
from service.device import Measurement
from service.fdi.decision import FdiStatus
from service.fdi.monitor import FaultMonitor
from service.model import ScaledModel
from service.trajectory import Trajectory

log = logging.getLogger(__name__)

# members bound once: a class attribute lookup on an Enum costs ~0.1 us, this is per sample
_NONE = IsolatedFault.NONE
_UNISOLATED = IsolatedFault.UNKNOWN
_DRIFT = IsolatedFault.POSITION_SENSOR_DRIFT
_BIASES = frozenset(f for f, c in STRATEGY_OF.items() if c is PRESSURE_BIAS)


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
        #: the reading's correction (a sensor fault's strategy), None: none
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
        #: added to the valve command (a null-shift strategy), 0: none
        self.command_offset = 0.0
        self.marks = ReferenceMark(cfg.accommodation.reference_mark_m)
        self.check = TrackingCheck(cfg.accommodation, cfg.runtime.period_s)

    # --- what the strategies use ------------------------------------------------------------
    def hold_adaptation_until(self, t_s: float) -> None:
        """The ARC's adaptation held until ``t_s`` (a corrected transient is not learnt)."""
        self._hold_until_s = t_s

    def remember_estimates(self, arc: ArcController) -> None:
        """The ARC's estimates now, kept (once) to roll back to."""
        if self._theta_at_detection is None:
            self._theta_at_detection = arc.estimates()

    def restore_remembered(self, arc: ArcController, restore: bool) -> None:
        """The kept estimates restored (``restore``) or dropped."""
        if self._theta_at_detection is not None:
            if restore:
                arc.restore_estimates(self._theta_at_detection)
            self._theta_at_detection = None

    @property
    def marks_seen(self) -> int:
        """Reference-mark passes a drift correction used."""
        return self.marks.seen

    # --- the measurement -------------------------------------------------------------------
    def corrected(self, t_s: float, m: Measurement) -> Measurement:
        """Sensor-fault accommodation: the faulty reading replaced by its estimate from
        analytical redundancy (its strategy's correction)."""
        marks = self.marks
        if marks.mark_m is not None:  # (per sample: no call for an axis without a mark)
            marks.observe(t_s, m)
        c = self.correction
        if c is None:
            return m
        return CORRECTION_OF[c.fault].correct(self, t_s, m, c)

    def commanded(self, command: float) -> float:
        """The command sent to the valve for the controller's ``command`` (the offset of a
        command strategy added, within the spool's range)."""
        offset = self.command_offset
        if offset == 0.0:
            return command
        return min(max(command + offset, -1.0), 1.0)

    @property
    def position_uncertainty_m(self) -> float:
        """How far the corrected position may be off [m]: the position correction applied
        since the last absolute reference (a mark pass), 0 without a correction."""
        c = self.correction
        if c is None or c.fault is not _DRIFT:
            return 0.0
        return abs(c.size - self.marks.anchor_m)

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
            self.check.learn(tracking_error_m)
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
        self._start(t_s, fault)

    # --- the accommodation check, a second fault -------------------------------------------
    def _check(self, t_s: float, error_m: float) -> None:
        """Does the hypothesis explain the data? After the hand-over and ``check_settle_s``,
        the tracking over ``check_window_s`` is compared with the healthy tracking before
        the detection; worse than ``check_ratio`` times it (and above ``check_floor_m``):
        withdrawn, reported unexplained, held. (The residual side of the check is the
        monitor's watch: an alarm the compensated fault does not explain and no second
        fault accounts for ends as UNKNOWN, see :meth:`_second_fault`.)"""
        if self.check.done or self.started_s is None or self.safe_stop_position_m is not None:
            return  # (held: no hypothesis is being used to control)
        acc = self.cfg.accommodation
        since = t_s - self.started_s - acc.ramp_s - acc.check_settle_s
        if not self.check.add(since, error_m):
            return
        if self.active is _DRIFT and self.marks.seen > 0:
            # the reference mark checks a drift correction absolutely at every pass (the
            # offset it measures against the one predicted): the tracking, which includes
            # the transient before the first mark, is not the test then
            log.info("accommodation check at t=%.3f s: drift correction verified by %d "
                     "reference mark passes", t_s, self.marks.seen)
            return
        rms, base, limit = self.check.verdict()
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
        self.command_offset = 0.0
        self.active = None
        self.withdrawn = True
        self._hold_until_s = float("inf")
        arc.hold_adaptation(True)
        self.safe_stop(t_s, why)

    def _has_room(self, strategy: Compensation, arc: ArcController) -> bool:
        """A second compensation only where the first leaves room: one of each kind."""
        room = strategy.room
        if room is Room.MEASUREMENT:
            return self.correction is None
        if room is Room.CONTROLLER:
            return arc.compensation is None
        if room is Room.COMMAND:
            return self.command_offset == 0.0
        return False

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
        if not self.confirmed(fault):
            return False  # (reported; acted on once a test or a second detector confirms)
        self.second = iso
        if iso is _UNISOLATED:
            self._unexplained(t_s, "an alarm the compensated fault does not explain")
            return True
        strategy = STRATEGY_OF.get(iso)
        started = (strategy is not None and self._has_room(strategy, arc)
                   and strategy.start(self, t_s, fault))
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

    def _hold_unconfirmed_drift(self, t_s: float) -> None:
        """A drift reported but not corrected, on an axis without a reference mark: the
        reading walks away from the rod, so the axis is held (homing required) once the
        offset built up reaches ``accommodation.drift_hold_m``."""
        if self.marks.mark_m is not None or self.monitor is None:
            return
        drift = self.monitor.drift_estimate(t_s)
        limit = self.cfg.accommodation.drift_hold_m
        if drift is not None and abs(drift[1]) >= limit and self.safe_stop_position_m is None:
            self.correction_capped = True
            self.safe_stop(t_s, f"unconfirmed position drift: offset {drift[1] * 1e3:.3g} mm "
                           f"since it began, at the {limit * 1e3:g} mm hold; homing required")

    def confirmed(self, fault: FdiStatus) -> bool:
        """Only a confirmed isolation is acted on (docs/accommodation.md, "Confirmed
        only"): by an active test, by two detectors agreeing, or by a detector whose evidence
        needs no test; an unknown fault stops the axis unconfirmed only where no test can
        run (``fdi.active_tests: never``), as the seed's design does."""
        if fault.confidence >= 1.0 or not self.cfg.accommodation.confirmed_only:
            return True
        return fault.isolated is _UNISOLATED and self.cfg.fdi.active_tests == "never"

    def _start(self, t_s: float, fault: FdiStatus) -> None:
        iso = fault.isolated
        if iso is _DRIFT and not self.confirmed(fault):
            self._hold_unconfirmed_drift(t_s)
        if iso is _NONE or not self.confirmed(fault):
            return
        strategy = STRATEGY_OF.get(iso)
        if strategy is not None and strategy.start(self, t_s, fault):
            self.active = iso
            self.started_s = t_s

    # --- between detection and isolation, and after a fault is gone ------------------------
    def _hold_adaptation(self, arc: ArcController, fault: FdiStatus) -> None:
        """What the adaptation learns between detection and isolation is the unknown fault.
        A sensor fault, once isolated, rolls the estimates back to their values at detection
        (a component fault keeps them: they absorbed part of it)."""
        if fault.alarm and fault.isolated is _NONE:
            self.remember_estimates(arc)
            return
        if self._theta_at_detection is not None:  # (per sample: no call when none is kept)
            self.restore_remembered(arc, restore=fault.isolated not in COMPONENT_FAULTS)

    def _bias_cleared(self, t_s: float, arc: ArcController) -> bool:
        """A corrected pressure bias that goes away (the strategy's own check)."""
        c = self.correction
        if self.monitor is None or c is None or c.fault not in _BIASES:
            return False
        return PRESSURE_BIAS.cleared(self, t_s, arc)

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
