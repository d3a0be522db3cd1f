"""Discontinuous-projection adaptive robust backstepping controller (ARC), seed "Fact 1".

Design (docs/controller.md, sections C1-C6), with x1 position, x2 velocity (estimated),
PLbar the scaled load pressure and theta the parameter vector of service/model.py:

    z1 = x1 - x1d,   z2 = x2 - x2eq,  x2eq = x1d' - k1 z1                       (C1)
    alpha2 = alpha2a + alpha2s
    alpha2a = th1 x2eq' + thb x2 + thc S_f(x2) - th2,  alpha2s = -k2s z2             (C2)
    z3 = PLbar - alpha2                                                          (C3)
    alpha3a = thbeta f_v x2 + alpha2'_c - z2 / w3,     alpha3s = -k3s z3           (C4)
    u = (alpha3a + alpha3s) / (thq G(x, sign(alpha3a + alpha3s)))                 (C5)
    theta_hat' = Proj(-Gamma tau),  tau = phi2 z2 + w3 phi3 z3,
    phi2 = [x2eq', x2, S_f, -1, 0, 0],  phi3 = [0, 0, 0, 0, f_v x2, -G u]        (C6)

The sign of u is the sign of the numerator of (C5) and G > 0 for both signs, so u is
continuous through zero: the valve sign switching of g3/g4 causes no chattering.
Discontinuous projection in discrete time: each estimate is clipped to its bounds after
the update, so it can never leave them.
"""

from dataclasses import dataclass

import numpy as np

from service.config import ArcConfig
from service.model import N_THETA, TH_B, TH_BETA, TH_C, TH_D, TH_M, TH_Q, ScaledModel
from service.trajectory import TrajectoryPoint


@dataclass(frozen=True, slots=True)
class ArcOutput:
    command: float
    z1: float
    z2: float
    z3: float
    alpha2: float
    alpha3: float
    saturated: bool


class ArcController:
    def __init__(self, model: ScaledModel, cfg: ArcConfig, period_s: float) -> None:
        self.model = model
        self.cfg = cfg
        self.period_s = period_s
        self.gamma = np.array(cfg.adaptation_rates, dtype=np.float64)
        self.theta_hat = model.theta.nominal.copy()
        self.lower = model.theta.lower
        self.upper = model.theta.upper
        self._gamma = self.gamma.tolist()
        self._lower = self.lower.tolist()
        self._upper = self.upper.tolist()

    def reset_estimates(self) -> None:
        self.theta_hat = self.model.theta.nominal.copy()

    def alpha2_terms(
        self, ref: TrajectoryPoint, x1: float, x2: float, th: np.ndarray
    ) -> tuple[float, float, float, float, float, float]:
        """(z1, z2, x2eq', alpha2, d alpha2/dx1, d alpha2/dx2) and (via t) the partials."""
        k1, k2s = self.cfg.k1_per_s, self.cfg.k2s
        z1 = x1 - ref.position_m
        z2 = x2 - ref.velocity_m_per_s + k1 * z1
        x2eq_dot = ref.acceleration_m_per_s2 - k1 * (x2 - ref.velocity_m_per_s)
        sf, dsf = self.model.friction_shape(x2)
        alpha2 = th[TH_M] * x2eq_dot + th[TH_B] * x2 + th[TH_C] * sf - th[TH_D] - k2s * z2
        da_dx1 = -k2s * k1
        da_dx2 = -th[TH_M] * k1 + th[TH_B] + th[TH_C] * dsf - k2s
        return z1, z2, x2eq_dot, alpha2, da_dx1, da_dx2

    def alpha2_dt(self, ref: TrajectoryPoint, th: np.ndarray) -> float:
        """Partial time derivative of alpha2 through the trajectory (C2)."""
        k1, k2s = self.cfg.k1_per_s, self.cfg.k2s
        return float(th[TH_M] * (ref.jerk_m_per_s3 + k1 * ref.acceleration_m_per_s2)
                     + k2s * (ref.acceleration_m_per_s2 + k1 * ref.velocity_m_per_s))

    def step(self, ref: TrajectoryPoint, x1: float, x2: float, p1_pa: float, p2_pa: float,
             periods: int = 1) -> ArcOutput:
        """Command for this sample and one adaptation step of ``periods`` sample times."""
        m = self.model
        th = self.theta_hat.tolist()  # Python floats: much faster scalar arithmetic
        c = self.cfg
        z1, z2, x2eq_dot, alpha2, da_dx1, da_dx2 = self.alpha2_terms(ref, x1, x2, th)
        pl = m.load_pressure(p1_pa, p2_pa)
        z3 = pl - alpha2
        x2dot_hat = m.acceleration(th, pl, x2)
        alpha2_dot = da_dx1 * x2 + da_dx2 * x2dot_hat + self.alpha2_dt(ref, th)
        fv = m.f_v(x1)
        alpha3 = th[TH_BETA] * fv * x2 + alpha2_dot - z2 / c.w3 - c.k3s * z3
        g = m.flow_gain(x1, p1_pa, p2_pa, alpha3 >= 0.0)
        u_free = alpha3 / (th[TH_Q] * g)
        u = min(max(u_free, -1.0), 1.0)
        saturated = u != u_free
        if c.adapt:
            sf, _ = m.friction_shape(x2)
            tau = (x2eq_dot * z2, x2 * z2, sf * z2, -z2, c.w3 * fv * x2 * z3, -c.w3 * g * u * z3)
            dt = self.period_s * periods
            # discontinuous projection in discrete time: clip into [lower, upper]
            self.theta_hat = np.array([
                min(max(t - dt * gm * tv, lo), hi)
                for t, gm, tv, lo, hi in zip(th, self._gamma, tau, self._lower, self._upper,
                                             strict=True)])
        assert self.theta_hat.shape == (N_THETA,)
        return ArcOutput(u, z1, z2, z3, alpha2, alpha3, saturated)
