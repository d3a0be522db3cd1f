"""Adaptive robust state reconstruction (seed eqs 16-18) and residual thresholds.

Reconstructed chamber pressures (docs/fdi.md section A), with volumes, driven by the
measured states and the current parameter estimates:

    P1_hat' = k (P1 - P1_hat) + beta_n/V1 [thb (-A1 v) + thq k_qn xv s1 - c_I C (P1 - P2) - c_1 C (P1 - Pr)]
    P2_hat' = k (P2 - P2_hat) + beta_n/V2 [thb ( A2 v) - thq k_qn xv s2 + c_I C (P1 - P2) - c_2 C (P2 - Pr)]

Residual r = P_hat - P. With |theta~_i| <= w_i and the uncertain-nonlinearity bound delta,
|r'| dynamics r' = -k r + e, |e| <= sum_i w_i |phi_i| + delta =: e_bar, so |r| <= rho with

    rho' = -k rho + e_bar      (discretised exactly for one period, e_bar held)

plus the sensor-noise band. **Adaptive**: w_i from the batch-LS confidence (k_sigma sigma_i,
floored) once a window has been accepted; **fixed**: w_i = the full uncertainty-set width.
Persistence: an alarm needs |r| > threshold for ``persistence`` consecutive samples.
"""

import math
from dataclasses import dataclass

import numpy as np


@dataclass(slots=True)
class ChannelState:
    estimate: float = math.nan
    residual: float = 0.0
    innovation: float = 0.0
    jump: float = 0.0
    rho: float = 0.0
    threshold: float = 0.0
    over: int = 0
    alarm: bool = False


class PressureReconstruction:
    """ARSR of P1 and P2 with residual thresholds (one variant: adaptive or fixed)."""

    def __init__(self, gain_per_s: float, period_s: float, noise_band_pa: float,
                 persistence: int) -> None:
        self.k = gain_per_s
        self.period_s = period_s
        self.decay = math.exp(-gain_per_s * period_s)
        self.noise_band = noise_band_pa
        self.persistence = persistence
        self.ch = (ChannelState(), ChannelState())

    def reset(self) -> None:
        self.ch = (ChannelState(), ChannelState())

    def step(self, meas: tuple[float, float], rates: tuple[float, float],
             bounds: tuple[float, float]) -> tuple[ChannelState, ChannelState]:
        """One sample: measured (P1, P2) [Pa], model rates [Pa/s], rate-error bounds [Pa/s]."""
        t, k = self.period_s, self.k
        for c, y, rate, ebar in zip(self.ch, meas, rates, bounds, strict=True):
            if math.isnan(c.estimate):
                c.estimate = y
                c.rho = 0.0
            innovation = y - c.estimate
            c.jump = innovation - c.innovation
            c.innovation = innovation
            c.residual = -innovation
            c.threshold = c.rho + self.noise_band
            c.over = c.over + 1 if abs(c.residual) > c.threshold else 0
            c.alarm = c.over >= self.persistence
            # propagate to the next sample: x_hat' = k (y - x_hat) + rate
            c.estimate += t * (k * innovation + rate)
            c.rho = self.decay * c.rho + (1.0 - self.decay) / k * ebar
        return self.ch


class VelocityReconstruction:
    """ARSR of the velocity (seed eq. 16): v_hat' = k (v - v_hat) + a_model, with the
    observer's velocity as the 'measured' x2 and a_model from the force equation."""

    def __init__(self, gain_per_s: float, period_s: float, noise_band: float,
                 persistence: int) -> None:
        self.k = gain_per_s
        self.period_s = period_s
        self.decay = math.exp(-gain_per_s * period_s)
        self.noise_band = noise_band
        self.persistence = persistence
        self.ch = ChannelState()

    def reset(self) -> None:
        self.ch = ChannelState()

    def step(self, v: float, accel: float, bound: float) -> ChannelState:
        c = self.ch
        if math.isnan(c.estimate):
            c.estimate = v
        innovation = v - c.estimate
        c.residual = -innovation
        c.threshold = c.rho + self.noise_band
        c.over = c.over + 1 if abs(c.residual) > c.threshold else 0
        c.alarm = c.over >= self.persistence
        c.estimate += self.period_s * (self.k * innovation + accel)
        c.rho = self.decay * c.rho + (1.0 - self.decay) / self.k * bound
        return c


def widths(lower: np.ndarray, upper: np.ndarray, nominal: np.ndarray) -> np.ndarray:
    """Worst-case |theta - theta_nominal| over the set: the fixed-threshold widths."""
    out: np.ndarray = np.maximum(upper - nominal, nominal - lower)
    return out
