"""The service's pure per-sample pipeline: measurement in, valve command (and internals) out.

The runtime (``service/runtime.py``) calls :meth:`Pipeline.step` once per valid sensor
frame with the sample time it derived from the frame counters; replay and evaluation call
the same object without a bus. No clock, bus or file in here.
"""

import logging
from typing import NamedTuple

import numpy as np

from dbc.messages import AccommodationState, IsolatedFault
from service.arc import ArcController
from service.config import ServiceConfig
from service.events import FaultEvents, ServiceEvent
from service.fdi.decision import FdiStatus
from service.fdi.monitor import FaultMonitor
from service.model import ScaledModel
from service.pid import PidController
from service.trajectory import Trajectory, TrajectoryPoint
from service.velocity import VelocityObserver

log = logging.getLogger(__name__)

_COMPONENT = frozenset({IsolatedFault.INTERNAL_LEAKAGE, IsolatedFault.CONTAMINATION_AIR,
                        IsolatedFault.CONTAMINATION_WATER})
# members bound once: a class attribute lookup on an Enum costs ~0.1 us, this is per sample
_NONE = IsolatedFault.NONE
_UNISOLATED = IsolatedFault.UNKNOWN
_P_BIAS = (IsolatedFault.P1_SENSOR_BIAS, IsolatedFault.P2_SENSOR_BIAS)
_DRIFT = IsolatedFault.POSITION_SENSOR_DRIFT
_LEAK = IsolatedFault.INTERNAL_LEAKAGE
_CONTAMINATION = (IsolatedFault.CONTAMINATION_AIR, IsolatedFault.CONTAMINATION_WATER)
_OFF, _ACTIVE, _SAFE_STOP = AccommodationState.OFF, AccommodationState.ACTIVE, AccommodationState.SAFE_STOP


class Measurement(NamedTuple):
    """One sensor sample as received (SI)."""

    position_m: float
    p1_pa: float
    p2_pa: float


class StepResult(NamedTuple):
    """What one pipeline step produced. ``command`` is the valve command in [-1, 1];
    ``fault`` the reported variant's status, ``accommodation`` the compensation state and
    ``events`` the fault events of this sample (service/events.py): everything downstream
    (the bus frames, the log, the summaries) reads the decisions from here."""

    command: float
    reference_m: float
    velocity_estimate_m_per_s: float
    z1_m: float = 0.0
    z2_m_per_s: float = 0.0
    z3: float = 0.0
    saturated: bool = False
    fault: FdiStatus | None = None
    accommodation: AccommodationState = AccommodationState.OFF
    events: tuple[ServiceEvent, ...] = ()


class Pipeline:
    """Estimator + controller of the service, stepped once per sensor sample."""

    def __init__(self, cfg: ServiceConfig) -> None:
        self.cfg = cfg
        period = cfg.runtime.period_s
        self.model = ScaledModel(cfg.model, cfg.arc.pressure_scale_pa)
        self.trajectory = Trajectory(cfg.trajectory)
        self.observer = VelocityObserver(cfg.arc.velocity_observer_rad_per_s, period)
        self.arc = ArcController(self.model, cfg.arc, period) if cfg.controller == "arc" else None
        self.pid = PidController(cfg.pid, period) if cfg.controller == "pid" else None
        self.monitor = FaultMonitor(cfg.fdi, cfg.model, period) if cfg.fdi.enabled else None
        self.samples = 0
        self._last_command = 0.0
        self.accommodating: IsolatedFault | None = None
        self._sensor_correction: tuple[str, float, float, float] | None = None
        self.safe_stop_position_m: float | None = None
        self.accommodation_started_s: float | None = None
        self._theta_at_detection: np.ndarray | None = None
        self._hold_until_s = -1.0  # ARC adaptation held until then (a corrected transient)
        self._windows_seen = 0
        self.last_measurement: Measurement | None = None
        self.last_reference: TrajectoryPoint | None = None
        self._events = FaultEvents()

    @property
    def theta_hat(self) -> np.ndarray:
        return self.arc.theta_hat if self.arc is not None else self.model.theta.nominal

    def _reference(self, t_s: float) -> TrajectoryPoint:
        """The trajectory, or after a safe stop the position held at rest."""
        if self.safe_stop_position_m is not None:
            return TrajectoryPoint(self.safe_stop_position_m, 0.0, 0.0, 0.0)
        return self.trajectory.sample(t_s)

    def _safe_stop(self, t_s: float, why: str) -> None:
        """Fault beyond the tolerable size: stop the trajectory and hold where it is."""
        if self.safe_stop_position_m is None:
            self.safe_stop_position_m = self.trajectory.sample(t_s).position_m
            log.warning("safe stop at t=%.3f s: %s; holding x = %.4f m", t_s, why,
                        self.safe_stop_position_m)

    def _corrected(self, t_s: float, m: Measurement) -> Measurement:
        """Sensor-fault accommodation: replace the faulty reading by its estimate from
        analytical redundancy (identified bias or drift removed), docs/accommodation.md."""
        c = self._sensor_correction
        if c is None:
            return m
        kind, size, rate, t_last = c
        if kind == "p1":
            return Measurement(m.position_m, m.p1_pa - size, m.p2_pa)
        if kind == "p2":
            return Measurement(m.position_m, m.p1_pa, m.p2_pa - size)
        # position drift: the offset grows with the rate; both are refined on the velocity
        # inconsistency the corrected reading still shows (rate: time constant 2 s)
        dt = t_s - t_last
        size += rate * dt
        dev = self.monitor.drift_rate() if self.monitor is not None else None
        if dev is not None:
            rate += dev * dt / 2.0
            size += 0.5 * dev * dt
        self._sensor_correction = (kind, size, rate, t_s)
        return Measurement(m.position_m - size, m.p1_pa, m.p2_pa)

    def _bias_cleared(self, t_s: float) -> bool:
        """A corrected pressure bias that goes away shows as the opposite step on the same
        channel: withdraw the correction (estimates rolled back to before the step)."""
        mon, c, arc = self.monitor, self._sensor_correction, self.arc
        if mon is None or c is None or c[0] not in ("p1", "p2") or arc is None:
            return False
        if mon.jump_pending:
            if self._theta_at_detection is None:
                self._theta_at_detection = arc.theta_hat.copy()
            arc.frozen = True
            return False
        j = mon.last_jump
        fault = _P_BIAS[0] if c[0] == "p1" else _P_BIAS[1]
        assert self.accommodation_started_s is not None
        cleared = (j is not None and j[0] is fault and j[2] > self.accommodation_started_s
                   and abs(j[1] + c[1]) < 0.3 * abs(c[1]))
        if self._theta_at_detection is not None:
            if cleared:
                arc.theta_hat = self._theta_at_detection
            self._theta_at_detection = None
        if not cleared:
            return False
        log.warning("%s bias cleared at t=%.3f s: correction withdrawn", c[0].upper(), t_s)
        self._sensor_correction = None
        self.accommodating = None
        self._hold_until_s = t_s + self.cfg.accommodation.ramp_s
        mon.restart(t_s)
        mon.forget_last_jump()
        return True

    def _hold_adaptation(self, fault: FdiStatus) -> None:
        """What the adaptation learns between detection and isolation is the unknown fault.
        A sensor fault, once isolated, rolls the estimates back to their values at detection
        (a component fault keeps them: they absorbed part of it), docs/accommodation.md."""
        assert self.arc is not None
        if fault.alarm and fault.isolated is _NONE:
            if self._theta_at_detection is None:
                self._theta_at_detection = self.arc.theta_hat.copy()
            return
        if fault.isolated not in _COMPONENT and self._theta_at_detection is not None:
            self.arc.theta_hat = self._theta_at_detection
        self._theta_at_detection = None

    def _accommodate(self, fault: FdiStatus, t_s: float) -> None:
        """Start the fault-compensating control once a component fault is isolated."""
        acc = self.cfg.accommodation
        if not acc.enabled or self.arc is None:
            return
        # the transient of a corrected (or uncorrected) reading is not learnt from
        self.arc.frozen = t_s < self._hold_until_s
        if self.accommodating is None:
            self._hold_adaptation(fault)
        elif self.accommodating not in _COMPONENT and self._bias_cleared(t_s):
            return
        if (self.accommodating is not None and self.monitor is not None
                and self.accommodating in _COMPONENT and self.monitor.fault_cleared()):
            log.warning("fault %s cleared at t=%.3f s: compensation withdrawn",
                        self.accommodating.name, t_s)
            self.arc.withdraw_compensation(acc.ramp_s)
            self.monitor.restart(t_s)
            self.accommodating = None
            return
        comp = self.arc.compensation
        if (comp is not None and comp.kind == "leakage" and comp.blend >= 1.0
                and comp.theta_f >= comp.theta_f_max * 0.999):
            self._safe_stop(t_s, "leakage estimate at the maximum tolerable size")
        if self.accommodating is not None:
            if self.accommodating in _COMPONENT and self.monitor is not None:
                e = self.monitor.est
                if e.accepted_windows != self._windows_seen:  # a newer identification
                    self._windows_seen = e.accepted_windows
                    tb = e.bulk_modulus_pa / self.model.beta_n
                    self.arc.track_identified(tb, tb * e.flow_gain_factor,
                                              self.cfg.fdi.hop_s / acc.identified_tau_s)
            return
        iso = fault.isolated
        if iso is _NONE:
            return
        if iso is _UNISOLATED:  # detected, still not isolated after the timeout
            self._safe_stop(t_s, "fault detected but not isolated within "
                            f"{self.cfg.fdi.isolation_timeout_s:g} s")
            return
        if iso in _P_BIAS:
            self._sensor_correction = ("p1" if iso is _P_BIAS[0] else "p2",
                                       fault.size, 0.0, t_s)
            if self.monitor is not None:  # the detectors see the corrected reading too
                self.monitor.reset_residuals()
            self._hold_until_s = t_s + acc.ramp_s
            self.accommodating = iso
            self.accommodation_started_s = t_s
            return
        if (iso is _DRIFT and acc.position_drift
                and self.monitor is not None):
            drift = self.monitor.drift_estimate()
            if drift is None:
                return
            rate, offset = drift
            fd = self.cfg.fdi
            # a drift that began before the check's window: add what it built up before
            lag = fd.drift_confirm_s + fd.drift_window_s * min(
                1.0, fd.drift_threshold_m_per_s / max(abs(rate), 1e-9))
            offset += rate * max(0.0, lag - fd.drift_window_s)
            self._sensor_correction = ("x", offset, rate, t_s)
            self.monitor.restart_drift_windows()
            self._hold_until_s = t_s + acc.ramp_s
            self.accommodating = iso
            self.accommodation_started_s = t_s
            return
        if iso is _LEAK and self.monitor is not None:
            if fault.size > acc.max_internal_leakage_m3_per_s_pa:
                self._safe_stop(t_s, f"leakage {fault.size:.3g} beyond "
                                f"{acc.max_internal_leakage_m3_per_s_pa:.3g} m^3/(s Pa)")
            est = self.monitor.est
            beta = est.bulk_modulus_pa
            theta0 = beta * fault.size / (self.model.beta_n * 1e-12)
            theta_max = beta * acc.max_internal_leakage_m3_per_s_pa / (self.model.beta_n * 1e-12)
            self.arc.gamma_leak = acc.leakage_adaptation_rate
            tb = beta / self.model.beta_n
            self.arc.start_leakage_compensation(theta0, theta_max, acc.ramp_s,
                                                (tb, tb * est.flow_gain_factor),
                                                acc.identified_band)
        elif iso in _CONTAMINATION:
            b = self.cfg.model.bulk_modulus_pa
            f = acc.max_contamination_fraction
            if not b.min * (1.0 - f) <= fault.size <= b.max * (1.0 + f):
                self._safe_stop(t_s, f"bulk modulus {fault.size:.3g} Pa beyond the tolerable range")
            kq = self.monitor.est.flow_gain_factor if self.monitor is not None else 1.0
            self.arc.start_contamination_compensation(
                iso is _CONTAMINATION[0], fault.size / self.model.beta_n, kq,
                acc.max_contamination_fraction, acc.ramp_s, acc.identified_band)
        else:
            return
        self.accommodating = iso
        self.accommodation_started_s = t_s

    def reset(self) -> None:
        """After a communication outage: restart the estimators (parameters are kept)."""
        self.observer.initialised = False
        self._last_command = 0.0
        if self.monitor is not None:  # the windows straddle the gap: start afresh
            self.monitor.restart_after_gap()
        if self.pid is not None:
            self.pid.reset()

    def step(self, t_s: float, m: Measurement, periods: int = 1,
             node_active: bool = True) -> StepResult:
        """One sample at service time t_s; ``periods`` sample times since the last one.

        ``node_active``: the valve node reports that it applies our commands (CiA 408
        ACTIVE). When it does not (HOLD, a fault reaction with the spool at centre), the
        models are driven with the command it does apply (0) and the ARC does not adapt:
        its estimates must not learn an open loop."""
        self.samples += 1
        if not node_active:
            self._last_command = 0.0
        m = self._corrected(t_s, m)
        ref = self._reference(t_s)
        self.last_measurement, self.last_reference = m, ref  # what the recorder logs
        pl = self.model.load_pressure(m.p1_pa, m.p2_pa)
        accel = self.model.acceleration(self.theta_hat, pl, self.observer.velocity_m_per_s)
        v = self.observer.update(m.position_m, accel, periods)
        fault = None
        if self.monitor is not None:
            # the command computed at the previous sample is the one acting from now on
            self.monitor.step(t_s, m.position_m, m.p1_pa, m.p2_pa, v, self._last_command,
                              periods)
            fault = self.monitor.status(self.cfg.fdi.variant)
            self._accommodate(fault, t_s)
        if self.arc is not None:
            x1, x2, p1, p2, ref_c = m.position_m, v, m.p1_pa, m.p2_pa, ref
            if self.cfg.arc.predict_delay:
                # the command acts one period later (transport delay): control the predicted
                # state at t + T (docs/controller.md, section D)
                t_ = self.cfg.arc.prediction_horizon_s
                comp = self.arc.compensation
                leak = 0.0
                if comp is not None and comp.kind in ("leakage", "withdraw-leakage"):
                    # the compensated leakage belongs in the prediction too
                    leak = comp.blend * comp.theta_f * self.model.beta_n * 1e-12
                x1, x2, p1, p2 = self.model.predict(self.arc.theta_hat, x1, x2, p1, p2,
                                                    self._last_command, accel, t_, leak)
                ref_c = self.trajectory.sample(t_s + t_)
            out = self.arc.step(ref_c, x1, x2, p1, p2, periods, adapt=node_active)
            self._last_command = out.command
            return StepResult(out.command, ref.position_m, v, out.z1, out.z2, out.z3, out.saturated,
                              fault, *self._decisions(fault))
        assert self.pid is not None
        u, sat = self.pid.command(ref.position_m - m.position_m, ref.velocity_m_per_s, periods)
        self._last_command = u
        return StepResult(u, ref.position_m, v, m.position_m - ref.position_m, 0.0, 0.0, sat, fault,
                          *self._decisions(fault))

    def _decisions(self, fault: FdiStatus | None) -> tuple[AccommodationState,
                                                           tuple[ServiceEvent, ...]]:
        """The accommodation state and the fault events of this sample."""
        if self.safe_stop_position_m is not None:
            state = _SAFE_STOP
        else:
            state = _OFF if self.accommodating is None else _ACTIVE
        return state, self._events.update(fault, self.accommodating, self.safe_stop_position_m)
