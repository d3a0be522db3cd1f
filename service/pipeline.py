"""The service's pure per-sample pipeline: measurement in, valve command (and internals) out.

The runtime (``service/runtime.py``) calls :meth:`Pipeline.step` once per valid sensor
frame with the sample time it derived from the frame counters; replay and evaluation call
the same object without a bus. No clock, bus or file in here.
"""

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

    from dbc.codec import IsolatedFault
    from service.config import ServiceConfig
    from service.fdi.monitor import FdiStatus
    from service.trajectory import TrajectoryPoint

log = logging.getLogger(__name__)


def _component_faults() -> frozenset["IsolatedFault"]:
    from dbc.codec import IsolatedFault

    return frozenset({IsolatedFault.INTERNAL_LEAKAGE, IsolatedFault.CONTAMINATION_AIR,
                      IsolatedFault.CONTAMINATION_WATER})


_COMPONENT = _component_faults()


@dataclass(frozen=True, slots=True)
class Measurement:
    """One sensor sample as received (SI)."""

    position_m: float
    p1_pa: float
    p2_pa: float


@dataclass(frozen=True, slots=True)
class StepResult:
    """What one pipeline step produced. ``command`` is the valve command in [-1, 1]."""

    command: float
    reference_m: float
    velocity_estimate_m_per_s: float
    z1_m: float = 0.0
    z2_m_per_s: float = 0.0
    z3: float = 0.0
    saturated: bool = False
    fault: "FdiStatus | None" = None


class Pipeline:
    """Estimator + controller of the service, stepped once per sensor sample."""

    def __init__(self, cfg: "ServiceConfig") -> None:
        from service.arc import ArcController
        from service.model import ScaledModel
        from service.pid import PidController
        from service.trajectory import Trajectory
        from service.velocity import VelocityObserver

        self.cfg = cfg
        period = cfg.runtime.period_s
        self.model = ScaledModel(cfg.model, cfg.arc.pressure_scale_pa)
        self.trajectory = Trajectory(cfg.trajectory)
        self.observer = VelocityObserver(cfg.arc.velocity_observer_rad_per_s, period)
        self.arc = ArcController(self.model, cfg.arc, period) if cfg.controller == "arc" else None
        self.pid = PidController(cfg.pid, period) if cfg.controller == "pid" else None
        from service.fdi.monitor import FaultMonitor

        self.monitor = FaultMonitor(cfg.fdi, cfg.model, period) if cfg.fdi.enabled else None
        self.samples = 0
        self._last_command = 0.0
        self.accommodating: IsolatedFault | None = None
        self._sensor_correction: tuple[str, float, float] | None = None
        self.safe_stop_position_m: float | None = None
        self.accommodation_started_s: float | None = None

    @property
    def theta_hat(self) -> "np.ndarray":
        return self.arc.theta_hat if self.arc is not None else self.model.theta.nominal

    def _reference(self, t_s: float) -> "TrajectoryPoint":
        """The trajectory, or after a safe stop the position held at rest."""
        if self.safe_stop_position_m is not None:
            from service.trajectory import TrajectoryPoint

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
        kind, size, t0 = c
        if kind == "x" and self.monitor is not None and self.monitor.drift_mean is not None:
            # keep refining the rate on the remaining velocity inconsistency (tau 2 s)
            size += self.monitor.drift_mean * self.cfg.runtime.period_s / 2.0
            self._sensor_correction = (kind, size, t0)
        if kind == "p1":
            return Measurement(m.position_m, m.p1_pa - size, m.p2_pa)
        if kind == "p2":
            return Measurement(m.position_m, m.p1_pa, m.p2_pa - size)
        return Measurement(m.position_m - size * (t_s - t0), m.p1_pa, m.p2_pa)

    def _accommodate(self, fault: "FdiStatus", t_s: float) -> None:
        """Start the fault-compensating control once a component fault is isolated."""
        from dbc.codec import IsolatedFault

        acc = self.cfg.accommodation
        if not acc.enabled or self.arc is None:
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
            return
        iso = fault.isolated
        if iso in (IsolatedFault.P1_SENSOR_BIAS, IsolatedFault.P2_SENSOR_BIAS):
            self._sensor_correction = ("p1" if iso is IsolatedFault.P1_SENSOR_BIAS else "p2",
                                       fault.size, 0.0)
            if self.monitor is not None:  # the detectors see the corrected reading too
                self.monitor.reset_residuals()
            self.accommodating = iso
            self.accommodation_started_s = t_s
            return
        if (iso is IsolatedFault.POSITION_SENSOR_DRIFT and fault.isolation_time_s is not None
                and acc.position_drift):
            fd = self.cfg.fdi
            # the drift began about (confirm + window * threshold / rate) before isolation
            lag = fd.drift_confirm_s + fd.drift_window_s * min(
                1.0, fd.drift_threshold_m_per_s / max(abs(fault.size), 1e-9))
            self._sensor_correction = ("x", fault.size, fault.isolation_time_s - lag)
            self.accommodating = iso
            self.accommodation_started_s = t_s
            return
        if iso is IsolatedFault.INTERNAL_LEAKAGE and self.monitor is not None:
            if fault.size > acc.max_internal_leakage_m3_per_s_pa:
                self._safe_stop(t_s, f"leakage {fault.size:.3g} beyond "
                                f"{acc.max_internal_leakage_m3_per_s_pa:.3g} m^3/(s Pa)")
            est = self.monitor.est
            beta = est.bulk_modulus_pa
            theta0 = beta * fault.size / (self.model.beta_n * 1e-12)
            theta_max = beta * acc.max_internal_leakage_m3_per_s_pa / (self.model.beta_n * 1e-12)
            self.arc.gamma_leak = acc.leakage_adaptation_rate
            self.arc.start_leakage_compensation(theta0, theta_max, acc.ramp_s)
        elif iso in (IsolatedFault.CONTAMINATION_AIR, IsolatedFault.CONTAMINATION_WATER):
            b = self.cfg.model.bulk_modulus_pa
            f = acc.max_contamination_fraction
            if not b.min * (1.0 - f) <= fault.size <= b.max * (1.0 + f):
                self._safe_stop(t_s, f"bulk modulus {fault.size:.3g} Pa beyond the tolerable range")
            kq = self.monitor.est.flow_gain_factor if self.monitor is not None else 1.0
            self.arc.start_contamination_compensation(
                iso is IsolatedFault.CONTAMINATION_AIR, fault.size / self.model.beta_n, kq,
                acc.max_contamination_fraction, acc.ramp_s, acc.identified_band)
        else:
            return
        self.accommodating = iso
        self.accommodation_started_s = t_s

    def reset(self) -> None:
        """After a communication outage: restart the estimators (parameters are kept)."""
        self.observer.initialised = False
        self._last_command = 0.0
        if self.pid is not None:
            self.pid.reset()

    def step(self, t_s: float, m: Measurement, periods: int = 1) -> StepResult:
        """One sample at service time t_s; ``periods`` sample times since the last one."""
        self.samples += 1
        m = self._corrected(t_s, m)
        ref = self._reference(t_s)
        pl = self.model.load_pressure(m.p1_pa, m.p2_pa)
        accel = self.model.acceleration(self.theta_hat, pl, self.observer.velocity_m_per_s)
        v = self.observer.update(m.position_m, accel, periods)
        fault = None
        if self.monitor is not None:
            # the command computed at the previous sample is the one acting from now on
            self.monitor.step(t_s, m.position_m, m.p1_pa, m.p2_pa, v, self._last_command)
            fault = self.monitor.status(self.cfg.fdi.variant)
            self._accommodate(fault, t_s)
        if self.arc is not None:
            x1, x2, p1, p2, ref_c = m.position_m, v, m.p1_pa, m.p2_pa, ref
            if self.cfg.arc.predict_delay:
                # the command acts one period later (transport delay): control the predicted
                # state at t + T (docs/controller.md, section D)
                t_ = self.cfg.arc.prediction_horizon_s
                th = self.arc.theta_hat
                dp1, dp2 = self.model.pressure_rates(th, x1, x2, p1, p2, self._last_command)
                x1 = x1 + t_ * x2 + 0.5 * t_ * t_ * accel
                x2 = x2 + t_ * accel
                p1, p2 = p1 + t_ * dp1, p2 + t_ * dp2
                ref_c = self.trajectory.sample(t_s + t_)
            out = self.arc.step(ref_c, x1, x2, p1, p2, periods)
            self._last_command = out.command
            return StepResult(out.command, ref.position_m, v, out.z1, out.z2, out.z3, out.saturated,
                              fault)
        assert self.pid is not None
        u, sat = self.pid.command(ref.position_m - m.position_m, ref.velocity_m_per_s, periods)
        self._last_command = u
        return StepResult(u, ref.position_m, v, m.position_m - ref.position_m, 0.0, 0.0, sat, fault)
