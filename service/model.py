"""The service's scaled model of the axis (docs/controller.md, sections M1-M4).

Pressures are scaled by S_c (``arc.pressure_scale_pa``, bar by default). With the load
pressure P_L = P1 - Abar P2, Abar = A2/A1, and the parameter vector

    theta = [theta1, theta_b, theta_c, theta_2, theta_beta, theta_q]
          = [m, b, F_c, d_n] / (A1 S_c),  beta_e / beta_n,  beta_e k_q / (beta_n k_qn)

the model of seed eqs (1)-(5) (leakage left to the robust terms, seed Remark 1) reads

    theta1 x2' = PLbar - theta_b x2 - theta_c S_f(x2) + theta_2 + Delta_1 / (A1 S_c)   (M1)
    PLbar'     = -theta_beta f_v(x1) x2 + theta_q G(x, sign u) u + Delta_3'              (M2)
    f_v  = beta_n (A1/V1 + Abar A2/V2) / S_c
    G    = beta_n k_qn (s1/V1 + Abar s2/V2) / S_c,  s1 = sqrt(Ps - P1) | sqrt(P1 - Pr),
                                                    s2 = sqrt(P2 - Pr) | sqrt(Ps - P2)  (u >= 0 | u < 0)

All bounds come from the service's own config (uncertainty sets: docs/reference_plant.md).
"""

import math
from dataclasses import dataclass

import numpy as np
from numba import njit  # explicit signatures: compiled (or loaded from cache) at import

from service.config import ModelConfig

N_THETA = 6
TH_M, TH_B, TH_C, TH_D, TH_BETA, TH_Q = range(N_THETA)
THETA_NAMES = ("theta1_mass", "theta_b_damping", "theta_c_coulomb", "theta2_force",
               "theta_beta", "theta_q")
#: smallest pressure drop used in the flow functions (keeps G > 0 near supply/tank)
MIN_DROP_PA = 1.0e5


@njit("UniTuple(f8, 2)(b1, f8, f8, f8, f8)", cache=True)
def land_drops(opening_positive: bool, p1: float, p2: float, ps: float,
               pr: float) -> tuple[float, float]:
    """Pressure drops across the two metering lands (seed eqs 4-5): (Ps - P1, P2 - Pr) for
    a positive opening (P -> A), (P1 - Pr, Ps - P2) for a negative one."""
    if opening_positive:
        return ps - p1, p2 - pr
    return p1 - pr, ps - p2


@njit("f8(f8, f8, f8, f8, f8)", cache=True)
def supply_land_error(p: float, s: float, ps_lo: float, ps_hi: float, droop: float) -> float:
    """Largest |sqrt(Ps' - p) - s| over the supply pressures Ps' the service allows:
    [ps_lo - droop, ps_hi], ``s`` = sqrt(Ps - p) at the supply pressure the model uses
    (docs/fdi.md, "Supply pressure")."""
    lo = math.sqrt(max(ps_lo - droop - p, MIN_DROP_PA))
    hi = math.sqrt(max(ps_hi - p, MIN_DROP_PA))
    return max(abs(hi - s), abs(s - lo))


@dataclass(frozen=True, slots=True)
class ThetaSet:
    nominal: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


class ScaledModel:
    def __init__(self, cfg: ModelConfig, pressure_scale_pa: float) -> None:
        self.cfg = cfg
        self.sc = pressure_scale_pa
        self.a1 = cfg.area_head_m2
        self.a2 = cfg.area_rod_m2
        self.abar = self.a2 / self.a1
        self.vh1 = cfg.volume_head_m3
        self.vh2 = cfg.volume_rod_m3
        self.ps = cfg.supply_pressure_pa
        self.pr = cfg.return_pressure_pa
        self.vc = cfg.coulomb_smoothing_m_per_s
        self.beta_n = cfg.bulk_modulus_pa.nominal
        self.kq_n = cfg.flow_gain_m3_per_s_sqrt_pa.nominal
        self.theta = self._theta_set()
        self._consts = np.array((cfg.position_limit_m, self.vh1, self.vh2, self.a1, self.a2,
                                 self.ps, self.pr, self.beta_n, self.kq_n))

    def set_supply_pressure(self, supply_pa: float) -> None:
        """The supply pressure the model uses from now on (service/supply.py)."""
        self.ps = supply_pa
        self._consts[5] = supply_pa

    def _theta_set(self) -> ThetaSet:
        c = self.cfg
        f = self.a1 * self.sc
        rows = [
            (c.mass_kg.nominal / f, c.mass_kg.min / f, c.mass_kg.max / f),
            (c.viscous_damping_n_s_per_m.nominal / f, c.viscous_damping_n_s_per_m.min / f,
             c.viscous_damping_n_s_per_m.max / f),
            (c.coulomb_friction_n.nominal / f, c.coulomb_friction_n.min / f,
             c.coulomb_friction_n.max / f),
            (c.lumped_force_n.nominal / f, c.lumped_force_n.min / f, c.lumped_force_n.max / f),
            (1.0, c.bulk_modulus_pa.min / self.beta_n, c.bulk_modulus_pa.max / self.beta_n),
            (1.0,
             c.bulk_modulus_pa.min * c.flow_gain_m3_per_s_sqrt_pa.min / (self.beta_n * self.kq_n),
             c.bulk_modulus_pa.max * c.flow_gain_m3_per_s_sqrt_pa.max / (self.beta_n * self.kq_n)),
        ]
        arr = np.array(rows, dtype=np.float64)
        return ThetaSet(arr[:, 0].copy(), arr[:, 1].copy(), arr[:, 2].copy())

    def load_pressure(self, p1_pa: float, p2_pa: float) -> float:
        """PLbar = (P1 - Abar P2) / S_c."""
        return (p1_pa - self.abar * p2_pa) / self.sc

    def volumes(self, x1_m: float) -> tuple[float, float]:
        lim = self.cfg.position_limit_m
        x = min(max(x1_m, -lim), lim)
        return self.vh1 + self.a1 * x, self.vh2 - self.a2 * x

    def friction_shape(self, v: float) -> tuple[float, float]:
        """S_f(v) = tanh(v / v_c) and dS_f/dv."""
        s = math.tanh(v / self.vc)
        return s, (1.0 - s * s) / self.vc

    def acceleration(self, theta: np.ndarray, pl_bar: float, v: float) -> float:
        """x2' of (M1) without the uncertainty, m/s^2."""
        return _acceleration(theta, pl_bar, v, self.vc)

    def f_v(self, x1_m: float) -> float:
        v1, v2 = self.volumes(x1_m)
        return self.beta_n * (self.a1 / v1 + self.abar * self.a2 / v2) / self.sc

    def flow_gain(self, x1_m: float, p1_pa: float, p2_pa: float, opening_positive: bool) -> float:
        """G(x, sign u) of (M2): PLbar' per unit command at nominal beta and k_q, > 0."""
        v1, v2 = self.volumes(x1_m)
        d1, d2 = land_drops(opening_positive, p1_pa, p2_pa, self.ps, self.pr)
        s1 = math.sqrt(max(d1, MIN_DROP_PA))
        s2 = math.sqrt(max(d2, MIN_DROP_PA))
        return self.beta_n * self.kq_n * (s1 / v1 + self.abar * s2 / v2) / self.sc

    def predict(self, theta: np.ndarray, x1_m: float, v: float, p1_pa: float, p2_pa: float,
                u: float, accel: float, horizon_s: float,
                leak: float = 0.0) -> tuple[float, float, float, float]:
        """(x1, x2, P1, P2) ``horizon_s`` ahead (docs/controller.md, section D): constant
        acceleration, and the pressure rates of seed eqs (2)-(5) with x_v = u and the
        estimates theta (leakage neglected), plus an internal leakage term: ``leak`` =
        beta_e C_tm [m^3/s] adds -leak (P1 - P2)/V1 to P1' and +leak (P1 - P2)/V2 to P2'."""
        return _predict(self._consts, theta, x1_m, v, p1_pa, p2_pa, u, accel, horizon_s, leak)


@njit("f8(f8[::1], f8, f8, f8)", cache=True)
def _acceleration(th: np.ndarray, pl: float, v: float, vc: float) -> float:
    return float((pl - th[TH_B] * v - th[TH_C] * math.tanh(v / vc) + th[TH_D]) / th[TH_M])


@njit("UniTuple(f8, 4)(f8[::1], f8[::1], f8, f8, f8, f8, f8, f8, f8, f8)", cache=True)
def _predict(k: np.ndarray, th: np.ndarray, x1: float, v: float, p1: float, p2: float, u: float,
             accel: float, t: float, leak: float) -> tuple[float, float, float, float]:
    """Compiled body of :meth:`ScaledModel.predict`; k = (position limit, V_h1, V_h2, A1,
    A2, Ps, Pr, beta_n, k_qn)."""
    lim, vh1, vh2, a1, a2, ps, pr, beta_n, kq_n = k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8]
    xc = min(max(x1, -lim), lim)
    v1 = vh1 + a1 * xc
    v2 = vh2 - a2 * xc
    d1, d2 = land_drops(u >= 0.0, p1, p2, ps, pr)
    q = th[TH_Q] * kq_n * u
    b = th[TH_BETA]
    dp1 = beta_n * (-b * a1 * v + q * math.sqrt(max(d1, 0.0))) / v1
    dp2 = beta_n * (b * a2 * v - q * math.sqrt(max(d2, 0.0))) / v2
    ql = leak * (p1 - p2)
    dp1 -= ql / v1
    dp2 += ql / v2
    return (x1 + t * v + 0.5 * t * t * accel, v + t * accel, p1 + t * dp1, p2 + t * dp2)
