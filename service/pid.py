"""PID + velocity feed-forward baseline (the industrial reference the ARC must beat).

    u = kp e + ki int(e) dt + kd de_f/dt + kff v_d,   e = x_d - x,

with the derivative taken on the filtered error (first-order low-pass) and a clamped,
conditionally integrating integrator (no wind-up while the command saturates).
"""

import math

from service.config import PidConfig


class PidController:
    def __init__(self, cfg: PidConfig, period_s: float) -> None:
        self.cfg = cfg
        self.period_s = period_s
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * cfg.derivative_filter_hz * period_s)
        self.reset()

    def reset(self) -> None:
        self._integral = 0.0
        self._e_filt: float | None = None
        self._de = 0.0

    def command(self, error_m: float, desired_velocity_m_per_s: float,
                periods: int = 1) -> tuple[float, bool]:
        """(u in [-1, 1], saturated?) for the current error."""
        c = self.cfg
        dt = self.period_s * periods
        if self._e_filt is None:
            self._e_filt = error_m
        e_prev = self._e_filt
        self._e_filt += self._alpha * (error_m - self._e_filt)
        self._de = (self._e_filt - e_prev) / dt
        u_free = c.kp_per_m * error_m + c.kd_s_per_m * self._de + c.kff_s_per_m * desired_velocity_m_per_s
        u = u_free + c.ki_per_m_s * self._integral
        saturated = abs(u) > 1.0
        if not saturated or (u > 0) != (error_m > 0):
            self._integral += error_m * dt
            limit = c.integrator_limit / c.ki_per_m_s if c.ki_per_m_s > 0 else 0.0
            self._integral = min(max(self._integral, -limit), limit)
        u = u_free + c.ki_per_m_s * self._integral
        return min(max(u, -1.0), 1.0), saturated
