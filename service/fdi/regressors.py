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

Beside the equation terms, each row carries the flow terms' sensitivity to the supply
pressure (docs/fdi.md, "Supply pressure"): with the supply land's sqrt(Ps - P) replaced
by its secant slope over the supply set (service/supply.py), an offset dPs of the supply
adds dPs x S to the equation and a droop D (Pa per m^3/s of flow Q drawn) adds D x (Q S);
S_A, D_A for F1, S_1, D_1 for F2, S_2, D_2 for F3. The batch LS turns them into a bound of
each estimate's bias (service/fdi/bls.py).
"""

import math

import numpy as np
from numba import njit  # explicit signatures: compiled (or loaded from cache) at import

from service.model import MIN_DROP_PA, land_drops

# raw column indices (first-order filtered bank)
(R_W, R_VDP, R_QA, R_E1, R_E2, R_V1P1, R_VP1, R_B1, R_Q1, R_V2P2, R_VP2, R_B2, R_Q2, R_DP,
 R_P1, R_P2, R_F, R_X, R_SF, R_ONE, R_SA, R_DA, R_S1, R_D1, R_S2, R_D2) = range(26)
N_RAW = 26
# second filter stage (H^2) applies to these raw columns
SECOND = (R_F, R_X, R_SF, R_ONE)
N_SECOND = len(SECOND)


class SpoolModel:
    """x_v'' = w^2 (u - x_v) - 2 zeta w x_v' (valve datasheet), exact zero-order-hold
    discretisation: [x, x']_k+1 = Phi [x, x']_k + Gamma u_k with Phi = expm(A T)."""

    def __init__(self, omega_rad_per_s: float, zeta: float, period_s: float) -> None:
        from scipy.linalg import expm

        w = omega_rad_per_s
        a = np.array([[0.0, 1.0, 0.0], [-w * w, -2.0 * zeta * w, w * w], [0.0, 0.0, 0.0]])
        e = expm(a * period_s)
        #: (p11, p12, g1, p21, p22, g2) and the state [x_v, x_v']
        self.k = np.array((e[0, 0], e[0, 1], e[0, 2], e[1, 0], e[1, 1], e[1, 2]))
        self.state = np.zeros(2)

    def step(self, u: float) -> float:
        """Spool position at the start of the period, then advance one period with u held."""
        return _spool_step(self.state, self.k, u)


@njit("f8(f8[::1], f8[::1], f8)", cache=True)
def _spool_step(s: np.ndarray, k: np.ndarray, u: float) -> float:
    x0, xd = s[0], s[1]
    s[0] = k[0] * x0 + k[1] * xd + k[2] * u
    s[1] = k[3] * x0 + k[4] * xd + k[5] * u
    return float(x0)


# stored row columns (one row per sample; see module doc)
(C_ZA, C_QA, C_E1A, C_E2A, C_ZB1, C_BB1, C_QB1, C_DB1, C_PB1, C_ZB2, C_BB2, C_QB2, C_DB2, C_PB2,
 C_ZM, C_MM, C_BM, C_CM, C_DM, C_IA, C_SA, C_DA, C_S1, C_D1, C_S2, C_D2) = range(26)
N_COLS = 26
#: the supply sensitivity columns: (offset, droop) of F1, F2 and F3
SUPPLY_COLS = ((C_SA, C_DA), (C_S1, C_D1), (C_S2, C_D2))
LEAK_SCALE = 1.0e-12  # leakage coefficients are estimated in units of 1e-12 m^3/(s Pa)


class RegressorBuilder:
    """Raw signals -> one row of filtered equation terms per sample."""

    def __init__(self, *, a1: float, a2: float, vh1: float, vh2: float, ps: float, pr: float,
                 beta_n: float, kq_n: float, mass_n: float, damping_n: float, coulomb_n: float,
                 force_scale_n: float, vc: float, lam: float, period_s: float,
                 beta_max: float | None = None, kq_max: float | None = None) -> None:
        """``beta_max``, ``kq_max``: the upper ends of the bulk modulus and flow gain sets
        (the flow error bound's scale; default the nominal values). The supply the rows
        use is ``ps`` exactly until :meth:`set_supply`."""
        self.a1, self.a2 = a1, a2  # the areas (the row matrix); the rest lives in consts
        self.lam = lam
        #: the derivative gain that makes lam' (1 - H) the backward difference of H exactly
        #: for the discrete filter h <- a h + (1 - a) x, a = exp(-lam T): (1 - a) / (a T) =
        #: (exp(lam T) - 1) / T. With lam itself, (1 - H) lam is 1 - lam T / 2 ... = 2.5 %
        #: short at lam T = 0.05, so every derivative term was 2.5 % small and every second
        #: derivative 5 %: identification found the mass 5 % high and the bulk modulus
        #: 3 % low (docs/fdi.md, "Discrete filters")
        self.lam_d = math.expm1(lam * period_s) / period_s
        # filter bank state: first stage over all raw columns, second over SECOND
        self.h1 = np.zeros(N_RAW)
        self.h2 = np.zeros(N_SECOND)
        self.started = np.zeros(1)  # 0: the next sample initialises the filters
        kq_hi = kq_n if kq_max is None else kq_max
        # (..., ps_lo, ps_hi, droop [Pa per m^3/s], k_q,max): see set_supply
        self.consts = np.array((a1, a2, vh1, vh2, ps, pr, vc, math.exp(-lam * period_s),
                                ps, ps, 0.0, kq_hi))
        self.sq = beta_n * kq_n
        self.sq_hi = (beta_n if beta_max is None else beta_max) * kq_hi
        self.sl = beta_n * LEAK_SCALE
        self.sb = beta_n
        self.sm, self.sbm, self.scm, self.sdm = mass_n, damping_n, coulomb_n, force_scale_n
        self.matrix = self._row_matrix()
        self.stack = np.zeros(2 * N_RAW + N_SECOND)

    def _row_matrix(self) -> np.ndarray:
        """Row = M @ [raw, H raw, H^2 raw(SECOND)]: every stored term is linear in these."""
        lam = self.lam_d
        nr, ns = N_RAW, len(SECOND)
        m = np.zeros((N_COLS, 2 * nr + ns))
        raw, h1, h2 = 0, nr, 2 * nr
        m[C_ZA, raw + R_W], m[C_ZA, h1 + R_W], m[C_ZA, h1 + R_VDP] = lam, -lam, -1.0
        m[C_QA, h1 + R_QA] = self.sq
        m[C_E1A, h1 + R_E1] = self.sl
        m[C_E2A, h1 + R_E2] = self.sl
        # internal-leakage regressor of F1: (A1 - A2)(P1 - P2), as a combination of the two
        m[C_IA] = (self.a1 - self.a2) * (-m[C_E1A] / self.a2 + m[C_E2A] / self.a1)
        m[C_ZB1, raw + R_V1P1], m[C_ZB1, h1 + R_V1P1], m[C_ZB1, h1 + R_VP1] = lam, -lam, -1.0
        m[C_BB1, h1 + R_B1] = self.sb
        m[C_QB1, h1 + R_Q1] = self.sq
        m[C_DB1, h1 + R_DP] = -self.sl
        m[C_PB1, h1 + R_P1] = -self.sl
        m[C_ZB2, raw + R_V2P2], m[C_ZB2, h1 + R_V2P2], m[C_ZB2, h1 + R_VP2] = lam, -lam, 1.0
        m[C_BB2, h1 + R_B2] = self.sb
        m[C_QB2, h1 + R_Q2] = self.sq
        m[C_DB2, h1 + R_DP] = self.sl
        m[C_PB2, h1 + R_P2] = -self.sl
        m[C_ZM, h2 + 0] = 1.0
        m[C_MM, raw + R_X] = lam * lam * self.sm
        m[C_MM, h1 + R_X] = -2.0 * lam * lam * self.sm
        m[C_MM, h2 + 1] = lam * lam * self.sm
        m[C_BM, h1 + R_X], m[C_BM, h2 + 1] = lam * self.sbm, -lam * self.sbm
        m[C_CM, h2 + 2] = self.scm
        m[C_DM, h2 + 3] = -self.sdm
        for col, raw_col in ((C_SA, R_SA), (C_DA, R_DA), (C_S1, R_S1), (C_D1, R_D1),
                             (C_S2, R_S2), (C_D2, R_D2)):
            m[col, h1 + raw_col] = self.sq_hi
        return m

    def set_supply(self, ps: float, ps_lo: float, ps_hi: float, droop: float) -> None:
        """The supply pressure the rows use, the interval the true one lies in apart from
        droop, and the droop per unit of flow drawn (service/supply.py)."""
        self.consts[4], self.consts[8], self.consts[9], self.consts[10] = ps, ps_lo, ps_hi, droop

    def update(self, x: float, p1: float, p2: float, v: float, xv: float,
               out: np.ndarray | None = None) -> np.ndarray:
        """Filtered equation terms of this sample (see the module doc), written into ``out``
        (a new row when None) and returned."""
        row = np.empty(N_COLS) if out is None else out
        _row(x, p1, p2, v, xv, self.consts, self.h1, self.h2, self.started, self.matrix,
             self.stack, row, 1)
        return row


@njit(cache=True)
def _raw_signals(x: float, p1: float, p2: float, v: float, xv: float, c: np.ndarray,
                 raw: np.ndarray) -> None:
    """The equations' raw signals of one sample into ``raw`` (the R_ columns), the supply
    land's sensitivities included; ``c`` as :func:`_row`'s."""
    a1, a2, vh1, vh2, ps, pr, vc = c[0], c[1], c[2], c[3], c[4], c[5], c[6]
    v1 = vh1 + a1 * x
    v2 = vh2 - a2 * x
    d1, d2 = land_drops(xv >= 0.0, p1, p2, ps, pr)
    s1 = math.sqrt(max(d1, MIN_DROP_PA))
    s2 = math.sqrt(max(d2, MIN_DROP_PA))
    dp = p1 - p2
    raw[R_W] = a2 * v1 * p1 + a1 * v2 * p2
    raw[R_VDP] = a1 * a2 * v * dp
    raw[R_QA] = xv * (a2 * s1 - a1 * s2)
    raw[R_E1] = -a2 * (p1 - pr)
    raw[R_E2] = -a1 * (p2 - pr)
    raw[R_V1P1] = v1 * p1
    raw[R_VP1] = a1 * v * p1
    raw[R_B1] = -a1 * v
    raw[R_Q1] = xv * s1
    raw[R_V2P2] = v2 * p2
    raw[R_VP2] = a2 * v * p2
    raw[R_B2] = a2 * v
    raw[R_Q2] = -xv * s2
    raw[R_DP] = dp
    raw[R_P1] = p1 - pr
    raw[R_P2] = p2 - pr
    raw[R_F] = a1 * p1 - a2 * p2
    raw[R_X] = x
    raw[R_SF] = math.tanh(v / vc)
    raw[R_ONE] = 1.0
    # the supply land's sensitivity to the supply pressure: the secant slope of
    # sqrt(Ps - P) down to the lowest supply allowed, droop included (docs/fdi.md,
    # "Supply pressure"); the flow drawn at the upper flow gain
    opening = xv >= 0.0
    p_supplied, s_supplied = (p1, s1) if opening else (p2, s2)
    flow = c[11] * abs(xv) * s_supplied
    drop = ps - c[8] + c[10] * flow
    slope = 0.5 / s_supplied
    if drop > 0.0:
        slope = max(slope, (s_supplied - math.sqrt(max(ps - drop - p_supplied, MIN_DROP_PA)))
                    / drop)
    sens = xv * slope
    raw[R_SA] = a2 * sens if opening else -a1 * sens
    raw[R_DA] = flow * raw[R_SA]
    raw[R_S1] = sens if opening else 0.0
    raw[R_D1] = flow * raw[R_S1]
    raw[R_S2] = 0.0 if opening else -sens
    raw[R_D2] = flow * raw[R_S2]


@njit(cache=True)
def _filter(raw: np.ndarray, a: float, periods: int, h1: np.ndarray, h2: np.ndarray,
            started: np.ndarray) -> None:
    """The first-order filter bank ``h1`` over the raw signals and its second stage ``h2``
    over SECOND (h <- a h + (1 - a) input; the first sample initialises them); over a gap
    of ``periods`` sample times they decay with a^periods."""
    if started[0] == 0.0:
        for i in range(N_RAW):
            h1[i] = raw[i]
        for j in range(N_SECOND):
            h2[j] = raw[SECOND[j]]
        started[0] = 1.0
    else:
        if periods > 1:
            a = a**periods
        b = 1.0 - a
        for i in range(N_RAW):
            h1[i] = h1[i] * a + b * raw[i]
        for j in range(N_SECOND):
            h2[j] = h2[j] * a + b * h1[SECOND[j]]


@njit(cache=True)
def _project(mat: np.ndarray, stack: np.ndarray, row: np.ndarray) -> None:
    """row = M @ stack."""
    n = stack.shape[0]
    for r in range(N_COLS):
        acc = 0.0
        for k in range(n):
            acc += mat[r, k] * stack[k]
        row[r] = acc


@njit(
    "void(f8, f8, f8, f8, f8, f8[::1], f8[::1], f8[::1], f8[::1], f8[:, ::1], f8[::1], "
    "f8[::1], i8)",
    cache=True)
def _row(x: float, p1: float, p2: float, v: float, xv: float, c: np.ndarray, h1: np.ndarray,
         h2: np.ndarray, started: np.ndarray, mat: np.ndarray, stack: np.ndarray,
         row: np.ndarray, periods: int) -> None:
    """Compiled body of :meth:`RegressorBuilder.update`: raw signals, the first-order filter
    bank over all of them and its second stage over SECOND (h <- a h + (1 - a) input, the
    discrete lam/(s + lam); the first sample initialises them), then
    row = M @ [raw, H raw, H^2 raw].
    ``c`` = (a1, a2, vh1, vh2, ps, pr, vc, a, ps_lo, ps_hi, droop, kq_max) with
    a = exp(-lam T); over a gap of ``periods`` sample times the filters decay with
    a^periods."""
    raw = stack[:N_RAW]
    _raw_signals(x, p1, p2, v, xv, c, raw)
    _filter(raw, c[7], periods, h1, h2, started)
    for i in range(N_RAW):
        stack[N_RAW + i] = h1[i]
    for j in range(N_SECOND):
        stack[2 * N_RAW + j] = h2[j]
    _project(mat, stack, row)


#: the compiled helpers as the fused kernels (``service/fdi/kernels.py``) import them
spool_step = _spool_step
regressor_row = _row
