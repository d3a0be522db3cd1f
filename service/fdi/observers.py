"""The sensor-fault observer bank (docs/fdi.md, section S): single-fault hypotheses fitted
to the two chambers' flow residuals over an exponential window.

Each chamber's flow equation, solved for the velocity, gives a residual in m/s: the
velocity the position sensor shows (through the observer) minus the velocity chamber i's
pressures and flows imply,

    r1 = (z1 - model1) / (theta_b beta_n A1)        (position + P1)
    r2 = -(z2 - model2) / (theta_b beta_n A2)       (position + P2)

with the filtered terms of the regressor row (service/fdi/regressors.py, F2 and F3) and the
slow estimates theta_b, theta_q, c_I. Each fault adds a known regressor times one unknown
to these residuals (derived in docs/fdi.md, "The observer bank"):

    position drift d [m/s]:       r1 += d,                      r2 += d
    P1 bias b1 [Pa]:              r1 += (g1 + l1) b1,  r2 += l2 b1
    P2 bias b2 [Pa]:              r1 -= l1 b2,         r2 -= (g2 + l2) b2
        g_i = th_q k_qn H[|xv| / (2 s_i)] / (th_b A_i),  l_i = c_I 1e-12 / (th_b A_i)
    internal leakage C:           r1 -= C H[dP] / A1,           r2 -= C H[dP] / A2
    external leakage 1 / 2:       r1 -= C1 H[P1 - Pr] / A1  /  r2 += C2 H[P2 - Pr] / A2
    flow gain error eps (nuisance): r_i += eps v_q,i (the flow-predicted velocity)

A pressure bias changes the flow the model predicts through the land's sqrt(dP) (its
regressor is never zero while the valve is open, of one sign whatever the direction), a
drifting position changes the velocity of both chambers alike (at rest too), a leakage
adds a flow proportional to a pressure. The bank keeps the exponentially weighted Gram
matrix of both chambers' rows over all these columns (time constant ``tau``), and fits each
hypothesis (its column and the nuisances) every sample: its estimate and its residual sum
of squares. The decision (service/fdi/isolation.py) compares each estimate with its own
healthy baseline and isolates the hypothesis that explains the change best.

Samples with the modelled spool opening below ``null_opening`` are not taken (the window
holds still): near null a real valve's underlap flows are what the lapped model lacks, up
to 1 % of the rated flow (3.4 mm/s of the head side's velocity), more than the drifts
looked for; the estimates then would follow the holding command, not the sensors.
"""

import math

import numpy as np
from numba import njit  # explicit signatures: compiled (or loaded from cache) at import

from service.fdi import regressors as rg
from service.model import MIN_DROP_PA, land_drops

# columns of the bank: drift, P1 bias, P2 bias, flow-gain error (nuisance), internal and
# external leakages; the last row/column of the Gram matrix is the residual y
COL_DRIFT, COL_B1, COL_B2, COL_Q, COL_I, COL_E1, COL_E2, COL_S1, COL_S2 = range(9)
N_BANK = 9
#: the nuisance columns fitted in every hypothesis: the flow gain's error, and each
#: chamber's direction-dependent flow offset (the lands' mismatch: a real valve's two
#: metering edges of one chamber are not equal, and the lapped model has them equal)
NUISANCE_COLS = (COL_Q, COL_S1, COL_S2)
#: the hypotheses' columns fitted beside the nuisance; rss index 0 is the nuisance alone
HYPOTHESIS_COLS = (COL_DRIFT, COL_B1, COL_B2, COL_I, COL_E1, COL_E2)
SENSOR_HYPOTHESES = ("drift", "p1_bias", "p2_bias")
#: biases are fitted in bar (the columns are scaled by this) for a well-conditioned Gram
BIAS_SCALE_PA = 1.0e5
# output fields: the three sensor estimates (m/s, Pa, Pa), then the rss of the nuisance
# alone and of each hypothesis of HYPOTHESIS_COLS, then the sensor estimates' unit
# variances (the diagonal of the inverse Gram at their column, in (m/s)^2 and Pa^2 per unit
# of rss: a deviation dev explains dev^2 / unit variance of the rss)
OUT_EST = 0
OUT_RSS = 3
OUT_UNIT_VAR = OUT_RSS + 1 + len(HYPOTHESIS_COLS)
N_OUT = OUT_UNIT_VAR + len(SENSOR_HYPOTHESES)
N_FIT = len(NUISANCE_COLS) + 1  # columns of one hypothesis' fit
# fields of the filter state: H[|xv|/(2 s1)], H[|xv|/(2 s2)], started, samples
F_G1, F_G2, F_STARTED, F_SAMPLES = range(4)


class ObserverBank:
    """The bank's state; :func:`bank_step` does the numerics (one compiled call)."""

    def __init__(self, tau_s: float, period_s: float, lam_rad_per_s: float, a1: float,
                 a2: float, beta_n: float, kq_n: float, ps: float, pr: float,
                 null_opening: float = 0.0) -> None:
        self.gram = np.zeros((N_BANK + 1, N_BANK + 1))
        self.filt = np.zeros(4)
        self.out = np.full(N_OUT, math.nan)
        # workspace of bank_step (allocated once, not per sample): the two chambers' rows,
        # one fit's matrix, right-hand side and solution vector, and its columns (the
        # nuisances, then the hypothesis')
        self.rows = np.zeros((2, N_BANK + 1))
        self.scratch = np.zeros((N_FIT + 2, N_FIT))
        self.cols = np.array((*NUISANCE_COLS, 0), dtype=np.int64)
        # (forgetting per sample, filter pole exp(-lam T), A1, A2, beta_n, k_qn, Ps, Pr,
        # null opening)
        self.consts = np.array((math.exp(-period_s / tau_s), math.exp(-lam_rad_per_s * period_s),
                                a1, a2, beta_n, kq_n, ps, pr, null_opening))
        self.tau_s = tau_s
        self.period_s = period_s

    @property
    def samples(self) -> int:
        return int(self.filt[F_SAMPLES])

    def set_supply(self, ps: float) -> None:
        self.consts[6] = ps

    def restart(self) -> None:
        """A fresh window (after an outage or a corrected reading)."""
        self.gram[:] = 0.0
        self.filt[:] = 0.0
        self.out[:] = math.nan

    def estimates(self) -> tuple[float, float, float] | None:
        """(drift [m/s], P1 bias [Pa], P2 bias [Pa]) of the last sample; None before any."""
        o = self.out
        if math.isnan(o[OUT_EST]):
            return None
        return float(o[OUT_EST]), float(o[OUT_EST + 1]), float(o[OUT_EST + 2])


@njit("UniTuple(f8, 3)(f8[:, ::1], i8[::1], f8[:, :], f8[:], f8[:], f8)", cache=True)
def _fit(g: np.ndarray, cols: np.ndarray, a: np.ndarray, b: np.ndarray, w: np.ndarray,
         yy: float) -> tuple[float, float, float]:
    """Least squares on the Gram's columns ``cols`` (Cholesky, in place on ``a``; ``b``, ``w``
    workspace of the same length): (residual sum of squares, the last column's coefficient,
    the last diagonal element of the inverse of the columns' Gram); NaNs when the columns
    are not excited enough to separate. With A = L L^T and L w = b, the last coefficient is
    w[-1] / L[-1, -1] and (A^-1)[-1, -1] = 1 / L[-1, -1]^2: no back substitution."""
    n = cols.shape[0]
    for i in range(n):
        b[i] = g[cols[i], g.shape[0] - 1]
        for j in range(n):
            a[i, j] = g[cols[i], cols[j]]
    # Cholesky a = L L^T (lower, in place)
    for j in range(n):
        d = a[j, j]
        for k in range(j):
            d -= a[j, k] * a[j, k]
        if d <= 1e-12 * (g[cols[j], cols[j]] + 1e-300):
            return math.nan, math.nan, math.nan
        d = math.sqrt(d)
        a[j, j] = d
        for i in range(j + 1, n):
            e = a[i, j]
            for k in range(j):
                e -= a[i, k] * a[j, k]
            a[i, j] = e / d
    # forward: L w = b; rss = yy - |w|^2
    for i in range(n):
        e = b[i]
        for k in range(i):
            e -= a[i, k] * w[k]
        w[i] = e / a[i, i]
    rss = yy
    for i in range(n):
        rss -= w[i] * w[i]
    last = a[n - 1, n - 1]
    return rss, w[n - 1] / last, 1.0 / (last * last)


@njit(cache=True)
def _accumulate(g: np.ndarray, x1: np.ndarray, x2: np.ndarray, forget: float) -> None:
    """The bank's Gram with forgetting: g <- forget g + x1 x1^T + x2 x2^T (both chambers'
    rows of this sample)."""
    n = N_BANK + 1
    for i in range(n):
        for j in range(i, n):
            v = forget * g[i, j] + x1[i] * x1[j] + x2[i] * x2[j]
            g[i, j] = v
            g[j, i] = v


@njit(cache=True)
def _fit_hypotheses(g: np.ndarray, scratch: np.ndarray, cols: np.ndarray,
                    out: np.ndarray) -> None:
    """The nuisances alone, then each hypothesis with them, fitted over the Gram ``g``:
    their rss, the sensor hypotheses' estimates and unit variances into ``out``."""
    yy = g[N_BANK, N_BANK]
    mat, rhs, w = scratch[:N_FIT], scratch[N_FIT], scratch[N_FIT + 1]
    h = N_FIT - 1  # the hypothesis' slot in cols
    # the nuisances alone
    out[OUT_RSS] = _fit(g, cols[:h], mat[:h, :h], rhs[:h], w[:h], yy)[0]
    for m in range(len(HYPOTHESIS_COLS)):
        cols[h] = HYPOTHESIS_COLS[m]
        rss, est, unit_var = _fit(g, cols, mat, rhs, w, yy)
        out[OUT_RSS + 1 + m] = rss
        if m < len(SENSOR_HYPOTHESES):
            unit = 1.0 if m == 0 else BIAS_SCALE_PA
            out[OUT_EST + m] = est * unit
            out[OUT_UNIT_VAR + m] = unit_var * unit * unit


@njit("void(f8[::1], f8, f8, f8, f8, f8, f8, f8[::1], f8[:, ::1], f8[::1], f8[::1], "
      "f8[:, ::1], f8[:, ::1], i8[::1])", cache=True)
def bank_step(row: np.ndarray, p1: float, p2: float, xv: float, th_b: float, th_q: float,
              c_i: float, k: np.ndarray, g: np.ndarray, f: np.ndarray, out: np.ndarray,
              rows: np.ndarray, scratch: np.ndarray, cols: np.ndarray) -> None:
    """One sample into the bank (``row``: this sample's regressor row; ``k``: the bank's
    constants; ``rows``, ``scratch``, ``cols``: its workspace) and every hypothesis fitted;
    results in ``out`` (see the module's fields)."""
    forget, pole, a1, a2, beta_n, kq_n, ps, pr = k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7]
    d1, d2 = land_drops(xv >= 0.0, p1, p2, ps, pr)
    s1 = math.sqrt(max(d1, MIN_DROP_PA))
    s2 = math.sqrt(max(d2, MIN_DROP_PA))
    raw1 = abs(xv) / (2.0 * s1)
    raw2 = abs(xv) / (2.0 * s2)
    if f[F_STARTED] == 0.0:
        f[F_G1], f[F_G2], f[F_STARTED] = raw1, raw2, 1.0
    else:
        f[F_G1] = pole * f[F_G1] + (1.0 - pole) * raw1
        f[F_G2] = pole * f[F_G2] + (1.0 - pole) * raw2
    if abs(xv) < k[8]:
        return  # inside the null region the lapped flow model does not hold (module doc)
    f[F_SAMPLES] += 1.0
    model1 = th_b * row[rg.C_BB1] + th_q * row[rg.C_QB1] + c_i * row[rg.C_DB1]
    model2 = th_b * row[rg.C_BB2] + th_q * row[rg.C_QB2] + c_i * row[rg.C_DB2]
    sc1 = 1.0 / (th_b * beta_n * a1)
    sc2 = 1.0 / (th_b * beta_n * a2)
    rows[:] = 0.0
    x1, x2 = rows[0], rows[1]
    x1[COL_DRIFT] = 1.0
    x2[COL_DRIFT] = 1.0
    # a bias also moves the known internal leakage's flow c_I 1e-12 (P1 - P2)
    l1 = c_i * rg.LEAK_SCALE / (th_b * a1) * BIAS_SCALE_PA
    l2 = c_i * rg.LEAK_SCALE / (th_b * a2) * BIAS_SCALE_PA
    x1[COL_B1] = th_q * kq_n * f[F_G1] / (th_b * a1) * BIAS_SCALE_PA + l1
    x2[COL_B1] = l2
    x1[COL_B2] = -l1
    x2[COL_B2] = -th_q * kq_n * f[F_G2] / (th_b * a2) * BIAS_SCALE_PA - l2
    x1[COL_Q] = th_q * row[rg.C_QB1] * sc1
    x2[COL_Q] = -th_q * row[rg.C_QB2] * sc2
    # leakages in 1e-12 m^3/(s Pa): row C_DB1 = -beta_n 1e-12 H[dP], C_PB1 = -beta_n 1e-12 H[P1]
    x1[COL_I] = row[rg.C_DB1] / (beta_n * a1)
    x2[COL_I] = row[rg.C_DB1] / (beta_n * a2)
    x1[COL_E1] = row[rg.C_PB1] / (beta_n * a1)
    x2[COL_E2] = -row[rg.C_PB2] / (beta_n * a2)
    # the lands' mismatch: a flow offset of each chamber that follows the opening's sign
    sign = 1.0 if xv >= 0.0 else -1.0
    x1[COL_S1] = sign
    x2[COL_S2] = sign
    x1[N_BANK] = (row[rg.C_ZB1] - model1) * sc1
    x2[N_BANK] = -(row[rg.C_ZB2] - model2) * sc2
    _accumulate(g, x1, x2, forget)
    _fit_hypotheses(g, scratch, cols, out)
