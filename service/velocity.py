"""Velocity (and position) estimate from the position sensor and the chamber pressures.

The bus carries no velocity. A discrete observer on [x, v] driven by the acceleration the
model predicts from the measured pressures (the "velocity from pressures" idea of
Garimella and Yao 2002), corrected by the position innovation:

    predict   x- = x + T v + T^2/2 a,   v- = v + T a,   a = a_model(P1, P2, v)
    correct   x  = x- + L1 (y - x-),    v  = v- + L2 (y - x-)

With A = [[1, T], [0, 1]], C = [1, 0] the error dynamics are (I - L C) A, whose
characteristic polynomial z^2 - (2 - L1 - L2 T) z + (1 - L1) is placed at a double pole
p = exp(-omega T):  L1 = 1 - p^2,  L2 = (1 - p)^2 / T  (docs/controller.md, section V).
A constant acceleration error d gives a velocity bias of about 2 d / omega.
"""

import math


class VelocityObserver:
    def __init__(self, omega_rad_per_s: float, period_s: float) -> None:
        p = math.exp(-omega_rad_per_s * period_s)
        self.period_s = period_s
        self.l1 = 1.0 - p * p
        self.l2 = (1.0 - p) ** 2 / period_s
        self.position_m = 0.0
        self.velocity_m_per_s = 0.0
        self.initialised = False

    def reset(self, position_m: float) -> None:
        """Start (again) at rest at the measured position."""
        self.position_m = position_m
        self.velocity_m_per_s = 0.0
        self.initialised = True

    def update(self, position_m: float, acceleration_m_per_s2: float, periods: int = 1) -> float:
        """One step of ``periods`` sample times with the model acceleration; returns v."""
        if not self.initialised:
            self.reset(position_m)
            return 0.0
        t = self.period_s * periods
        a = acceleration_m_per_s2
        x_pred = self.position_m + t * self.velocity_m_per_s + 0.5 * t * t * a
        v_pred = self.velocity_m_per_s + t * a
        innovation = position_m - x_pred
        self.position_m = x_pred + self.l1 * innovation
        self.velocity_m_per_s = v_pred + self.l2 * innovation
        return self.velocity_m_per_s
