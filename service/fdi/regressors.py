"""Filtered regressors of the pressure and force equations (docs/fdi.md, eqs F1-F4).

Every equation y = phi^T theta is passed through the same stable filter
H(s) = lam / (s + lam) (H^2 for the force equation), so no measured signal is
differentiated: s H(s) X = lam (X - H X) and s^2 H^2 X = lam^2 (X - 2 H X + H^2 X).

Raw signals per sample (SI): the measured position x, pressures P1, P2, the velocity
estimate v, and the modelled spool position xv (valve datasheet dynamics driven by the
commands the service sent).

(F1) velocity-free flow balance, A2 x (chamber 1) + A1 x (chamber 2):
     d/dt(A2 V1 P1 + A1 V2 P2) - A1 A2 v (P1 - P2)
       = beta k_q xv (A2 s1 - A1 s2) + beta C_tm (A1 - A2)(P1 - P2)
         - beta C_em1 A2 (P1 - Pr) - beta C_em2 A1 (P2 - Pr)
(F2) chamber 1: d/dt(V1 P1) - A1 v P1 = -beta A1 v + beta k_q xv s1 - beta C_tm dP - beta C_em1 P1
(F3) chamber 2: d/dt(V2 P2) + A2 v P2 =  beta A2 v - beta k_q xv s2 + beta C_tm dP - beta C_em2 P2
(F4) force:     A1 P1 - A2 P2 = m x'' + b x' + F_c S_f(v) - d_n
"""

import math

import numpy as np

from service.model import MIN_DROP_PA

# raw column indices (first-order filtered bank)
(R_W, R_VDP, R_QA, R_E1, R_E2, R_V1P1, R_VP1, R_B1, R_Q1, R_V2P2, R_VP2, R_B2, R_Q2, R_DP,
 R_P1, R_P2, R_F, R_X, R_SF, R_ONE) = range(20)
N_RAW = 20
# second filter stage (H^2) applies to these raw columns
SECOND = (R_F, R_X, R_SF, R_ONE)


class SpoolModel:
    """x_v'' = w^2 (u - x_v) - 2 zeta w x_v', integrated exactly enough (10 Euler sub-steps)."""

    def __init__(self, omega_rad_per_s: float, zeta: float, period_s: float) -> None:
        self.w2 = omega_rad_per_s**2
        self.c = 2.0 * zeta * omega_rad_per_s
        self.h = period_s / 10.0
        self.x = 0.0
        self.xd = 0.0

    def step(self, u: float) -> float:
        """Spool position at the start of the period, then advance one period with u held."""
        x0 = self.x
        x, xd, h = self.x, self.xd, self.h
        for _ in range(10):
            xdd = self.w2 * (u - x) - self.c * xd
            x += h * xd
            xd += h * xdd
        self.x, self.xd = x, xd
        return x0


def flow_roots(xv: float, p1: float, p2: float, ps: float, pr: float) -> tuple[float, float]:
    """sqrt of the land pressure drops for the sign of xv (seed eqs 4-5), floored."""
    if xv >= 0.0:
        d1, d2 = ps - p1, p2 - pr
    else:
        d1, d2 = p1 - pr, ps - p2
    return math.sqrt(max(d1, MIN_DROP_PA)), math.sqrt(max(d2, MIN_DROP_PA))


class FilterBank:
    """First-order filters over all raw columns and a second stage over SECOND."""

    def __init__(self, lam_rad_per_s: float, period_s: float) -> None:
        self.lam = lam_rad_per_s
        self.a = math.exp(-lam_rad_per_s * period_s)
        self.h1 = np.zeros(N_RAW)
        self.h2 = np.zeros(len(SECOND))
        self.started = False
        self._second = np.array(SECOND)

    def update(self, raw: np.ndarray) -> None:
        if not self.started:
            self.h1[:] = raw
            self.h2[:] = raw[self._second]
            self.started = True
            return
        a = self.a
        self.h1 *= a
        self.h1 += (1.0 - a) * raw
        self.h2 *= a
        self.h2 += (1.0 - a) * self.h1[self._second]


# stored row columns (one row per sample; see module doc)
(C_ZA, C_QA, C_E1A, C_E2A, C_ZB1, C_BB1, C_QB1, C_DB1, C_PB1, C_ZB2, C_BB2, C_QB2, C_DB2, C_PB2,
 C_ZM, C_MM, C_BM, C_CM, C_DM) = range(19)
N_COLS = 19
LEAK_SCALE = 1.0e-12  # leakage coefficients are estimated in units of 1e-12 m^3/(s Pa)


class RegressorBuilder:
    """Raw signals -> one row of filtered equation terms per sample."""

    def __init__(self, *, a1: float, a2: float, vh1: float, vh2: float, ps: float, pr: float,
                 beta_n: float, kq_n: float, mass_n: float, damping_n: float, coulomb_n: float,
                 force_scale_n: float, vc: float, lam: float, period_s: float) -> None:
        self.a1, self.a2, self.vh1, self.vh2, self.ps, self.pr = a1, a2, vh1, vh2, ps, pr
        self.vc = vc
        self.bank = FilterBank(lam, period_s)
        self.lam = lam
        self.sq = beta_n * kq_n
        self.sl = beta_n * LEAK_SCALE
        self.sb = beta_n
        self.sm, self.sbm, self.scm, self.sdm = mass_n, damping_n, coulomb_n, force_scale_n
        self.raw = np.zeros(N_RAW)
        self.row = np.zeros(N_COLS)

    def update(self, x: float, p1: float, p2: float, v: float, xv: float) -> np.ndarray:
        a1, a2, pr = self.a1, self.a2, self.pr
        v1 = self.vh1 + a1 * x
        v2 = self.vh2 - a2 * x
        s1, s2 = flow_roots(xv, p1, p2, self.ps, pr)
        dp = p1 - p2
        r = self.raw
        r[R_W] = a2 * v1 * p1 + a1 * v2 * p2
        r[R_VDP] = a1 * a2 * v * dp
        r[R_QA] = xv * (a2 * s1 - a1 * s2)
        r[R_E1] = -a2 * (p1 - pr)
        r[R_E2] = -a1 * (p2 - pr)
        r[R_V1P1] = v1 * p1
        r[R_VP1] = a1 * v * p1
        r[R_B1] = -a1 * v
        r[R_Q1] = xv * s1
        r[R_V2P2] = v2 * p2
        r[R_VP2] = a2 * v * p2
        r[R_B2] = a2 * v
        r[R_Q2] = -xv * s2
        r[R_DP] = dp
        r[R_P1] = p1 - pr
        r[R_P2] = p2 - pr
        r[R_F] = a1 * p1 - a2 * p2
        r[R_X] = x
        r[R_SF] = math.tanh(v / self.vc)
        r[R_ONE] = 1.0
        b = self.bank
        b.update(r)
        h, hh, lam = b.h1, b.h2, self.lam
        o = self.row
        o[C_ZA] = lam * (r[R_W] - h[R_W]) - h[R_VDP]
        o[C_QA] = h[R_QA] * self.sq
        o[C_E1A] = h[R_E1] * self.sl
        o[C_E2A] = h[R_E2] * self.sl
        o[C_ZB1] = lam * (r[R_V1P1] - h[R_V1P1]) - h[R_VP1]
        o[C_BB1] = h[R_B1] * self.sb
        o[C_QB1] = h[R_Q1] * self.sq
        o[C_DB1] = -h[R_DP] * self.sl
        o[C_PB1] = -h[R_P1] * self.sl
        o[C_ZB2] = lam * (r[R_V2P2] - h[R_V2P2]) + h[R_VP2]
        o[C_BB2] = h[R_B2] * self.sb
        o[C_QB2] = h[R_Q2] * self.sq
        o[C_DB2] = h[R_DP] * self.sl
        o[C_PB2] = -h[R_P2] * self.sl
        # second stage: hh = H^2 of (F, x, S_f, 1)
        o[C_ZM] = hh[0]
        o[C_MM] = lam * lam * (x - 2.0 * h[R_X] + hh[1]) * self.sm
        o[C_BM] = lam * (h[R_X] - hh[1]) * self.sbm
        o[C_CM] = hh[2] * self.scm
        o[C_DM] = -hh[3] * self.sdm
        return o
