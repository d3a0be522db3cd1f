"""Adaptive robust state reconstruction (seed eqs 16-18) and residual thresholds.

Reconstructed chamber pressures (docs/fdi.md section A), with volumes, driven by the
measured states and the current parameter estimates:

    P1_hat' = k (P1 - P1_hat) + beta_n/V1 [thb (-A1 v) + thq k_qn xv s1 - c_I C (P1 - P2) - c_1 C (P1 - Pr)]
    P2_hat' = k (P2 - P2_hat) + beta_n/V2 [thb ( A2 v) - thq k_qn xv s2 + c_I C (P1 - P2) - c_2 C (P2 - Pr)]

Residual r = P_hat - P. With |theta~_i| <= w_i and the uncertain-nonlinearity bound delta,
r' = -k r + e, |e| <= sum_i w_i |phi_i| + delta =: e_bar. The reconstruction is stepped by
forward Euler over each period T, x_hat+ = x_hat + T (k (y - x_hat) + rate), so the sampled
residual obeys r+ = (1 - k T) r + T e (e: the model error over the period), and with
0 < k T < 1 (checked when the config loads) |r| <= rho for the bound stepped the same way:

    rho+ = (1 - k T) rho + T e_bar,    rho = 0 at the first sample

(an exact exponential step for rho would let a model error inside its bound push |r| to
k T / (1 - exp(-k T)) rho, 10 % above it at k T = 0.2). Plus the sensor-noise band.
**Adaptive**: w_i from the batch-LS confidence (k_sigma sigma_i, floored) once a window has
been accepted; **fixed**: w_i = the full uncertainty-set width.
Persistence: an alarm needs |r| > threshold for ``persistence`` consecutive samples.
"""

import math

import numpy as np
from numba import njit  # explicit signatures: compiled (or loaded from cache) at import

from service.model import MIN_DROP_PA, land_drops, supply_land_error

# fields of one channel's state (a row of float64): the reconstruction x_hat, the residual
# r = x_hat - y, the innovation y - x_hat and its change since the last sample (``jump``),
# the bound rho, the threshold rho + noise band, the samples over it, and the alarm (0/1)
EST, RES, INNOV, JUMP, RHO, THR, OVER, ALARM = range(8)
N_FIELDS = 8


def fresh(*shape: int) -> np.ndarray:
    """State of reconstructions not started yet (the first sample initialises them)."""
    s = np.zeros((*shape, N_FIELDS))
    s[..., EST] = math.nan
    return s


def gains(gain_per_s: float, period_s: float, noise_band: float, persistence: int) -> np.ndarray:
    """The constants of one kind of channel: (T, k, 1 - k T, noise band, persistence).
    Raises ValueError unless 0 < k T < 1 (the forward-Euler step is then a contraction)."""
    k_t = gain_per_s * period_s
    if not 0.0 < k_t < 1.0:
        raise ValueError(f"ARSR gain x period = {k_t:g} must be in (0, 1)")
    return np.array((period_s, gain_per_s, 1.0 - k_t, noise_band, float(persistence)))


class Reconstructions:
    """The state of every variant's reconstructions (P1, P2 and the velocity) and the
    arrays the compiled step reads: the channels' gains, the model's constants and each
    variant's coefficients (rows of ``coef``)."""

    def __init__(self, variants: int, pressure_gains: np.ndarray, velocity_gains: np.ndarray,
                 model_consts: np.ndarray, coef: np.ndarray) -> None:
        self.pstate = fresh(variants, 2)
        self.vstate = fresh(variants)
        self.pgains = pressure_gains
        self.vgains = velocity_gains
        self.model_consts = model_consts
        self.coef = coef

    def reset(self) -> None:
        """Restart the reconstructions (the first sample initialises them again)."""
        self.pstate[:] = fresh(*self.pstate.shape[:-1])
        self.vstate[:] = fresh(*self.vstate.shape[:-1])


@njit("b1(f8[:], f8, f8, f8, f8[::1])", cache=True)
def channel_step(c: np.ndarray, y: float, rate: float, ebar: float, g: np.ndarray) -> bool:
    """One sample of one channel: residual and threshold now, then x_hat' = k (y - x_hat) +
    rate and rho' = -k rho + ebar stepped over one period, both by forward Euler (the same
    step, so rho bounds the sampled residual). Returns the alarm (``persistence`` samples
    in a row over the threshold)."""
    t, k, decay, noise, persistence = g[0], g[1], g[2], g[3], g[4]
    if math.isnan(c[EST]):
        c[EST] = y
        c[RHO] = 0.0
    innovation = y - c[EST]
    c[JUMP] = innovation - c[INNOV]
    c[INNOV] = innovation
    c[RES] = -innovation
    c[THR] = c[RHO] + noise
    c[OVER] = c[OVER] + 1.0 if abs(c[RES]) > c[THR] else 0.0
    alarm = c[OVER] >= persistence
    c[ALARM] = 1.0 if alarm else 0.0
    c[EST] += t * (k * innovation + rate)
    c[RHO] = decay * c[RHO] + t * ebar
    return bool(alarm)


# result bits of :func:`residuals_step` (bits 0..15: alarms of up to 8 variants)
ALARMS = 0xFFFF
JUMP_FLAG = 1 << 16

# model constants of :func:`residuals_step`
(M_A1, M_A2, M_VH1, M_VH2, M_PS, M_PR, M_BM, M_C1, M_C2, M_MASS, M_B, M_FC, M_VC, M_DM,
 M_DB, M_DC, M_MMIN, M_PS_LO, M_PS_HI, M_DROOP) = range(20)
N_MODEL = 20


@njit(cache=True)
def _drooped_land_errors(kq_hi: float, xv: float, opening: bool, p1: float, p2: float,
                         s1: float, s2: float, ds1: float, ds2: float, droop: float,
                         mc: np.ndarray) -> tuple[float, float]:
    """The supply land's flow-function errors (chamber 1's, chamber 2's) with the supply's
    droop under the flow drawn through it at the upper flow gain ``kq_hi``."""
    e1, e2 = ds1, ds2
    q_supply = kq_hi * abs(xv) * (s1 + ds1 if opening else s2 + ds2)
    if opening:
        e1 = supply_land_error(p1, s1, mc[M_PS_LO], mc[M_PS_HI], droop * q_supply)
    else:
        e2 = supply_land_error(p2, s2, mc[M_PS_LO], mc[M_PS_HI], droop * q_supply)
    return e1, e2


@njit(
    "i8(f8, f8, f8, f8, f8, f8[::1], f8[:, ::1], f8[:, :, ::1], f8[:, ::1], f8[::1], f8[::1], "
    "f8)",
    cache=True)
def residuals_step(x: float, p1: float, p2: float, v: float, xv: float, mc: np.ndarray,
                   coef: np.ndarray, pstate: np.ndarray, vstate: np.ndarray, pg: np.ndarray,
                   vg: np.ndarray, jump_threshold: float) -> int:
    """All variants' reconstructions for one sample (P1, P2 and the velocity).

    ``coef[i]`` = (beta, k_q, C_tm, C_em1, C_em2, w_beta, w_q, w_ctm, w_cem1, w_cem2) of
    variant i; ``pstate`` (variants, 2, N_FIELDS), ``vstate`` (variants, N_FIELDS).
    Returns a bit mask: bit 2i the pressure alarm of variant i, bit 2i+1 its velocity alarm
    (all in ALARMS), and JUMP_FLAG when an innovation of some variant changed by more than
    ``jump_threshold`` since the last sample (a sensor-bias step to look at).
    """
    a1, a2, pr = mc[M_A1], mc[M_A2], mc[M_PR]
    v1 = mc[M_VH1] + a1 * x
    v2 = mc[M_VH2] - a2 * x
    d1, d2 = land_drops(xv >= 0.0, p1, p2, mc[M_PS], pr)
    s1 = math.sqrt(max(d1, MIN_DROP_PA))
    s2 = math.sqrt(max(d2, MIN_DROP_PA))
    dp = p1 - p2
    # the supply land's flow function over the supply set (measured: its reading's error)
    opening = xv >= 0.0
    ds1 = supply_land_error(p1, s1, mc[M_PS_LO], mc[M_PS_HI], 0.0) if opening else 0.0
    ds2 = 0.0 if opening else supply_land_error(p2, s2, mc[M_PS_LO], mc[M_PS_HI], 0.0)
    # the supply's droop under the flow drawn from it (when it is not measured): at most
    # droop x the flow through the supply land at the upper flow gain
    droop = mc[M_DROOP]
    # the velocity channel: nominal force equation and the bound of its error
    fp = a1 * p1 - a2 * p2
    accel = (fp - mc[M_B] * v - mc[M_FC] * math.tanh(v / mc[M_VC])) / mc[M_MASS]
    accel_bound = mc[M_DM] * abs(fp) / mc[M_MASS] + (mc[M_DB] * abs(v) + mc[M_DC]) / mc[M_MMIN]
    bm = mc[M_BM]
    flags = 0
    for i in range(coef.shape[0]):
        beta, kq, ctm, cem1, cem2 = coef[i, 0], coef[i, 1], coef[i, 2], coef[i, 3], coef[i, 4]
        wb, wq, wl, we1, we2 = coef[i, 5], coef[i, 6], coef[i, 7], coef[i, 8], coef[i, 9]
        q1 = kq * xv * s1
        q2 = kq * xv * s2
        kq_hi = kq * (1.0 + wq)
        e1, e2 = ds1, ds2
        if droop > 0.0:
            e1, e2 = _drooped_land_errors(kq_hi, xv, opening, p1, p2, s1, s2, ds1, ds2, droop,
                                          mc)
        sup1 = bm * kq_hi * abs(xv) * e1
        sup2 = bm * kq_hi * abs(xv) * e2
        r1 = beta / v1 * (-a1 * v + q1 - ctm * dp - cem1 * (p1 - pr))
        r2 = beta / v2 * (a2 * v - q2 + ctm * dp - cem2 * (p2 - pr))
        base1 = wb * beta * (a1 * abs(v) + abs(q1)) + wq * beta * abs(q1) + bm * (
            wl * abs(dp) + we1 * abs(p1 - pr)) + mc[M_C1] + sup1
        base2 = wb * beta * (a2 * abs(v) + abs(q2)) + wq * beta * abs(q2) + bm * (
            wl * abs(dp) + we2 * abs(p2 - pr)) + mc[M_C2] + sup2
        alarm1 = channel_step(pstate[i, 0], p1, r1, base1 / v1, pg)
        alarm2 = channel_step(pstate[i, 1], p2, r2, base2 / v2, pg)
        if alarm1 or alarm2:
            flags |= 1 << (2 * i)
        if channel_step(vstate[i], v, accel, accel_bound, vg):
            flags |= 1 << (2 * i + 1)
        if abs(pstate[i, 0, JUMP]) > jump_threshold or abs(pstate[i, 1, JUMP]) > jump_threshold:
            flags |= JUMP_FLAG
    return flags


def widths(lower: np.ndarray, upper: np.ndarray, nominal: np.ndarray) -> np.ndarray:
    """Worst-case |theta - theta_nominal| over the set: the fixed-threshold widths."""
    out: np.ndarray = np.maximum(upper - nominal, nominal - lower)
    return out
