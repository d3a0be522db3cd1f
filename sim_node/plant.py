"""Single-rod cylinder + servovalve: right-hand side and fixed-step RK4 (pure, compiled).

State vector ``y`` (SI), see docs/plant_model.md for the derivation:

====  =================  =========================================
 idx  symbol             meaning
====  =================  =========================================
  0   x_L   [m]          rod position, 0 at mid-stroke
  1   v     [m/s]        rod velocity
  2   P1    [Pa]         head-side chamber pressure (gauge)
  3   P2    [Pa]         rod-side chamber pressure (gauge)
  4   x_v   [1]          normalised spool position
  5   w     [1/s]        spool velocity
====  =================  =========================================

Inputs held over one period (zero-order hold): the saturated valve command ``u`` [1] and
the external disturbance force ``f`` [N]. Parameters come packed by
:func:`sim_node.params.to_array`. The functions are compiled with numba; their
``.py_func`` attribute is the same code interpreted (used by the tests).
"""

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from sim_node.params import (
    I_A1,
    I_A2,
    I_BETA,
    I_CEM1,
    I_CEM2,
    I_CSTOP,
    I_CTM,
    I_DAMP,
    I_DPLIN,
    I_FC,
    I_KQ1,
    I_KQ2,
    I_KRELIEF,
    I_KSTOP,
    I_MASS,
    I_PCAV,
    I_PR,
    I_PRELIEF,
    I_PS,
    I_VC,
    I_VH1,
    I_VH2,
    I_WV,
    I_XMAX,
    I_XMIN,
    I_ZV,
)

N_STATES = 6
MIN_VOLUME_M3 = 1e-7

Vec = npt.NDArray[np.float64]


@njit(cache=True, fastmath=False)
def signed_sqrt(dp: float, dp_lin: float) -> float:
    """Regularised sign(dp) sqrt(|dp|): dp / (dp^2 + dp_lin^2)^(1/4).

    Equal to sqrt(dp) within 1 % for dp > 7 dp_lin; linear with slope 1/sqrt(dp_lin)
    through zero, so the flow law has a finite derivative at dP = 0 (docs eq. P6).
    """
    return dp / math.sqrt(math.sqrt(dp * dp + dp_lin * dp_lin))


@njit(cache=True)
def valve_flows(xv: float, p1: float, p2: float, p: Vec) -> tuple[float, float]:
    """Valve flows Q1 (into chamber 1) and Q2 (out of chamber 2), m^3/s: seed eqs (4)-(5)."""
    ps = p[I_PS]
    pr = p[I_PR]
    if xv >= 0.0:
        d1 = ps - p1
        d2 = p2 - pr
    else:
        d1 = p1 - pr
        d2 = ps - p2
    dl = p[I_DPLIN]
    return p[I_KQ1] * xv * signed_sqrt(d1, dl), p[I_KQ2] * xv * signed_sqrt(d2, dl)


@njit(cache=True)
def rhs(
    x: float, v: float, p1: float, p2: float, xv: float, w: float, u: float, f: float, p: Vec
) -> tuple[float, float, float, float, float, float]:
    """Time derivative of the state: seed eqs (1)-(5) plus end stops, relief, cavitation floor
    and second-order spool dynamics (docs/plant_model.md eqs P1-P8)."""
    a1 = p[I_A1]
    a2 = p[I_A2]
    # (P1) mechanics: m x'' = P1 A1 - P2 A2 - b v - F_c tanh(v / v_c) + f + F_stop
    force = p1 * a1 - p2 * a2 - p[I_DAMP] * v - p[I_FC] * math.tanh(v / p[I_VC]) + f
    if x > p[I_XMAX]:
        force -= p[I_KSTOP] * (x - p[I_XMAX]) + p[I_CSTOP] * v
    elif x < p[I_XMIN]:
        force -= p[I_KSTOP] * (x - p[I_XMIN]) + p[I_CSTOP] * v
    acc = force / p[I_MASS]
    # (P2)-(P3) chamber volumes
    v1 = max(p[I_VH1] + a1 * x, MIN_VOLUME_M3)
    v2 = max(p[I_VH2] - a2 * x, MIN_VOLUME_M3)
    q1, q2 = valve_flows(xv, p1, p2, p)
    pr = p[I_PR]
    q_int = p[I_CTM] * (p1 - p2)
    q_rel1 = p[I_KRELIEF] * max(p1 - p[I_PRELIEF], 0.0)
    q_rel2 = p[I_KRELIEF] * max(p2 - p[I_PRELIEF], 0.0)
    beta = p[I_BETA]
    # (P4)-(P5) continuity, seed eqs (2)-(3) plus relief flow
    dp1 = beta / v1 * (-a1 * v - q_int - p[I_CEM1] * (p1 - pr) + q1 - q_rel1)
    dp2 = beta / v2 * (a2 * v + q_int - p[I_CEM2] * (p2 - pr) - q2 - q_rel2)
    # (P7) cavitation floor: an expanding chamber near zero pressure stops decompressing
    pcav = p[I_PCAV]
    if dp1 < 0.0 and p1 < pcav:
        dp1 *= max(p1, 0.0) / pcav
    if dp2 < 0.0 and p2 < pcav:
        dp2 *= max(p2, 0.0) / pcav
    # (P8) spool: x_v'' = w_v^2 (u - x_v) - 2 zeta w_v x_v'
    wv = p[I_WV]
    dw = wv * wv * (u - xv) - 2.0 * p[I_ZV] * wv * w
    return v, acc, dp1, dp2, w, dw


@njit(cache=True)
def rk4_step(y: Vec, u: float, f: float, p: Vec, h: float) -> None:
    """One classical RK4 step of length h [s], in place, inputs held."""
    x, v, p1, p2, xv, w = y[0], y[1], y[2], y[3], y[4], y[5]
    a0, a1, a2, a3, a4, a5 = rhs(x, v, p1, p2, xv, w, u, f, p)
    hh = 0.5 * h
    b0, b1, b2, b3, b4, b5 = rhs(
        x + hh * a0, v + hh * a1, p1 + hh * a2, p2 + hh * a3, xv + hh * a4, w + hh * a5, u, f, p
    )
    c0, c1, c2, c3, c4, c5 = rhs(
        x + hh * b0, v + hh * b1, p1 + hh * b2, p2 + hh * b3, xv + hh * b4, w + hh * b5, u, f, p
    )
    d0, d1, d2, d3, d4, d5 = rhs(
        x + h * c0, v + h * c1, p1 + h * c2, p2 + h * c3, xv + h * c4, w + h * c5, u, f, p
    )
    s = h / 6.0
    y[0] = x + s * (a0 + 2.0 * (b0 + c0) + d0)
    y[1] = v + s * (a1 + 2.0 * (b1 + c1) + d1)
    y[2] = p1 + s * (a2 + 2.0 * (b2 + c2) + d2)
    y[3] = p2 + s * (a3 + 2.0 * (b3 + c3) + d3)
    y[4] = xv + s * (a4 + 2.0 * (b4 + c4) + d4)
    y[5] = w + s * (a5 + 2.0 * (b5 + c5) + d5)


@njit(cache=True)
def integrate_period(y: Vec, u: float, f: float, p: Vec, period_s: float, substeps: int) -> None:
    """Advance ``y`` in place over one control period with ``substeps`` RK4 steps (ZOH)."""
    h = period_s / substeps
    for _ in range(substeps):
        rk4_step(y, u, f, p, h)


def rhs_vector(y: Vec, u: float, f: float, p: Vec) -> Vec:
    """The right-hand side as an array (for tests and scipy)."""
    return np.array(rhs(y[0], y[1], y[2], y[3], y[4], y[5], u, f, p))
