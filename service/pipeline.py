"""The service's pure per-sample pipeline: measurement in, valve command (and internals) out.

The runtime (``service/runtime.py``) calls :meth:`Pipeline.step` once per valid sensor
frame with the sample time it derived from the frame counters; replay and evaluation call
the same object without a bus. No clock, bus or file in here.
"""

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

    from service.config import ServiceConfig
    from service.fdi.monitor import FdiStatus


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

    @property
    def theta_hat(self) -> "np.ndarray":
        return self.arc.theta_hat if self.arc is not None else self.model.theta.nominal

    def reset(self) -> None:
        """After a communication outage: restart the estimators (parameters are kept)."""
        self.observer.initialised = False
        self._last_command = 0.0
        if self.pid is not None:
            self.pid.reset()

    def step(self, t_s: float, m: Measurement, periods: int = 1) -> StepResult:
        """One sample at service time t_s; ``periods`` sample times since the last one."""
        self.samples += 1
        ref = self.trajectory.sample(t_s)
        pl = self.model.load_pressure(m.p1_pa, m.p2_pa)
        accel = self.model.acceleration(self.theta_hat, pl, self.observer.velocity_m_per_s)
        v = self.observer.update(m.position_m, accel, periods)
        fault = None
        if self.monitor is not None:
            # the command computed at the previous sample is the one acting from now on
            self.monitor.step(t_s, m.position_m, m.p1_pa, m.p2_pa, v, self._last_command)
            fault = self.monitor.status(self.cfg.fdi.variant)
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
