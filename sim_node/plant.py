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

The realism terms (docs/plant_model.md, "Realism": Stribeck friction, supply droop and
ripple, null underlap, entrained air; the pressure-sensor lag in
:func:`integrate_period_lagged`) are each behind a branch on its own parameter, so that with
all of them off every floating-point operation is the one of the reference model. Time
``t`` [s] enters only through the supply ripple; it defaults to 0 for callers without it.
"""

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from sim_node.params import (
    I_A1,
    I_A2,
    I_AIR,
    I_BETA,
    I_CEM1,
    I_CEM2,
    I_CSTOP,
    I_CTM,
    I_DAMP,
    I_DPLIN,
    I_FC,
    I_FS,
    I_KDROOP,
    I_KQ1,
    I_KQ2,
    I_KRELIEF,
    I_KSTOP,
    I_KU,
    I_MASS,
    I_NULL,
    I_PCAV,
    I_PR,
    I_PRELIEF,
    I_PS,
    I_RIPPLE,
    I_RIPPLE_HZ,
    I_TAU_P,
    I_VC,
    I_VH1,
    I_VH2,
    I_VS,
    I_WV,
    I_XMAX,
    I_XMIN,
    I_XU,
    I_ZV,
)

N_STATES = 6
MIN_VOLUME_M3 = 1e-7
#: atmospheric pressure [Pa]: the pressures are gauge, the entrained air sees P + P_ATM
P_ATM_PA = 101325.0
#: the air's absolute pressure is floored here [Pa] (a chamber at the cavitation floor)
MIN_ABS_PRESSURE_PA = 1000.0
#: Newton iterations solving P_s = P_s0 - k_droop Q_s(P_s) (docs/plant_model.md, R3)
DROOP_NEWTON_ITERATIONS = 6

Vec = npt.NDArray[np.float64]


@njit(cache=True, fastmath=False)
def signed_sqrt(dp: float, dp_lin: float) -> float:
    """Regularised sign(dp) sqrt(|dp|): dp / (dp^2 + dp_lin^2)^(1/4).

    Equal to sqrt(dp) within 1 % for dp > 7 dp_lin; linear with slope 1/sqrt(dp_lin)
    through zero, so the flow law has a finite derivative at dP = 0 (docs eq. P6).
    """
    return dp / math.sqrt(math.sqrt(dp * dp + dp_lin * dp_lin))


@njit(cache=True)
def signed_sqrt_slope(dp: float, dp_lin: float) -> float:
    """d signed_sqrt / d dp = (dp^2 / 2 + dp_lin^2) / (dp^2 + dp_lin^2)^(5/4), always > 0."""
    r = dp * dp + dp_lin * dp_lin
    return (0.5 * dp * dp + dp_lin * dp_lin) / (r * math.sqrt(math.sqrt(r)))


@njit(cache=True)
def valve_flows(xv: float, p1: float, p2: float, p: Vec) -> tuple[float, float]:
    """Valve flows Q1 (into chamber 1) and Q2 (out of chamber 2), m^3/s: seed eqs (4)-(5)."""
    return valve_flows_at(xv, p1, p2, p[I_PS], p)


@njit(cache=True)
def valve_flows_at(xv: float, p1: float, p2: float, ps: float, p: Vec) -> tuple[float, float]:
    """:func:`valve_flows` with the supply pressure ``ps`` [Pa] given."""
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
def underlap_opening(xv: float, p: Vec) -> float:
    """Relative opening of the null-underlap paths, 1 at x_v = 0 falling linearly to 0 at
    |x_v| = underlap width (docs/plant_model.md, R5)."""
    width: float = p[I_XU]
    return max(1.0 - abs(xv) / width, 0.0)


@njit(cache=True)
def underlap_flows(xv: float, p1: float, p2: float, ps: float, p: Vec) -> tuple[float, float]:
    """Net underlap flows into chamber 1 and into chamber 2 [m^3/s]: each chamber is open to
    supply and to tank through k_u lambda(x_v) s(dP) (R5). Zero for |x_v| >= the width."""
    lam = underlap_opening(xv, p)
    if lam <= 0.0:
        return 0.0, 0.0
    k = p[I_KU] * lam
    dl = p[I_DPLIN]
    pr = p[I_PR]
    qa = k * (signed_sqrt(ps - p1, dl) - signed_sqrt(p1 - pr, dl))
    qb = k * (signed_sqrt(ps - p2, dl) - signed_sqrt(p2 - pr, dl))
    return qa, qb


@njit(cache=True)
def supply_flow(xv: float, p1: float, p2: float, ps: float, p: Vec) -> tuple[float, float]:
    """Flow drawn from the supply port at supply pressure ``ps`` and its derivative with
    respect to ``ps``: the metering land open to supply (into chamber 1 for x_v >= 0, into
    chamber 2 for x_v < 0) plus the underlap's two supply paths [m^3/s, m^3/(s Pa)]."""
    dl = p[I_DPLIN]
    if xv >= 0.0:
        k = p[I_KQ1] * xv
        d = ps - p1
    else:
        k = -p[I_KQ2] * xv
        d = ps - p2
    q = k * signed_sqrt(d, dl)
    dq = k * signed_sqrt_slope(d, dl)
    if p[I_KU] > 0.0:
        lam = underlap_opening(xv, p)
        if lam > 0.0:
            ku = p[I_KU] * lam
            q += ku * (signed_sqrt(ps - p1, dl) + signed_sqrt(ps - p2, dl))
            dq += ku * (signed_sqrt_slope(ps - p1, dl) + signed_sqrt_slope(ps - p2, dl))
    return q, dq


@njit(cache=True)
def supply_pressure(xv: float, p1: float, p2: float, p: Vec, t: float = 0.0) -> float:
    """Supply pressure at the valve [Pa] at time ``t`` [s] and this state: the set point plus
    the pump ripple, less the droop k_droop Q_s (R3). With droop it solves
    P_s = P_s0(t) - k_droop Q_s(P_s) by Newton's method from P_s0(t); the map
    g(P) = P - P_s0 + k_droop Q_s(P) has g' >= 1, so the root is unique and smooth in the state."""
    ps0: float = p[I_PS]
    if p[I_RIPPLE] > 0.0:
        ps0 += p[I_RIPPLE] * math.sin(2.0 * math.pi * p[I_RIPPLE_HZ] * t)
    kd = p[I_KDROOP]
    if kd <= 0.0:
        return ps0
    ps = ps0
    for _ in range(DROOP_NEWTON_ITERATIONS):
        q, dq = supply_flow(xv, p1, p2, ps, p)
        ps -= (ps - ps0 + kd * q) / (1.0 + kd * dq)
    return ps


@njit(cache=True)
def effective_bulk_modulus(pg: float, beta: float, air: float) -> float:
    """Oil-and-hose modulus ``beta`` [Pa] in series with isothermal entrained air at gauge
    pressure ``pg`` [Pa]; ``air`` is the air's volume fraction at atmospheric pressure (R6).
    Exactly ``beta`` for air = 0."""
    if air <= 0.0:
        return beta
    pa = max(pg + P_ATM_PA, MIN_ABS_PRESSURE_PA)
    gas = air * P_ATM_PA / pa  # the air's volume at pa per unit total volume at atmosphere
    theta = gas / (1.0 - air + gas)
    return 1.0 / ((1.0 - theta) / beta + theta / pa)


@njit(cache=True)
def friction_level(v: float, p: Vec) -> float:
    """Stribeck friction level F_c + (F_s - F_c) exp(-(v / v_s)^2) [N] (R4); the friction
    force is this times tanh(v / v_c)."""
    fc: float = p[I_FC]
    fs: float = p[I_FS]
    r = v / p[I_VS]
    return fc + (fs - fc) * math.exp(-r * r)


@njit(cache=True)
def rhs(
    x: float, v: float, p1: float, p2: float, xv: float, w: float, u: float, f: float, p: Vec,
    t: float = 0.0,
) -> tuple[float, float, float, float, float, float]:
    """Time derivative of the state: seed eqs (1)-(5) plus end stops, relief, cavitation floor
    and second-order spool dynamics (docs/plant_model.md eqs P1-P8), and the realism terms
    R3-R6 where switched on. ``t`` [s] is the time (used by the supply ripple only)."""
    a1 = p[I_A1]
    a2 = p[I_A2]
    # (P1) mechanics: m x'' = P1 A1 - P2 A2 - b v - F_c tanh(v / v_c) + f + F_stop
    if p[I_FS] > p[I_FC]:  # (R4) Stribeck: F_c -> F_c + (F_s - F_c) exp(-(v / v_s)^2)
        force = p1 * a1 - p2 * a2 - p[I_DAMP] * v - friction_level(v, p) * math.tanh(v / p[I_VC]) + f
    else:
        force = p1 * a1 - p2 * a2 - p[I_DAMP] * v - p[I_FC] * math.tanh(v / p[I_VC]) + f
    if x > p[I_XMAX]:
        force -= p[I_KSTOP] * (x - p[I_XMAX]) + p[I_CSTOP] * v
    elif x < p[I_XMIN]:
        force -= p[I_KSTOP] * (x - p[I_XMIN]) + p[I_CSTOP] * v
    acc = force / p[I_MASS]
    # (P2)-(P3) chamber volumes
    v1 = max(p[I_VH1] + a1 * x, MIN_VOLUME_M3)
    v2 = max(p[I_VH2] - a2 * x, MIN_VOLUME_M3)
    # (R3) supply pressure with pump ripple and droop under flow
    # (F1) the lands meter from the hydraulic null, which a null-shift fault moves off the
    # spool's centre: the opening is the spool position less the null
    xh = xv - p[I_NULL]
    ps = supply_pressure(xh, p1, p2, p, t) if p[I_RIPPLE] > 0.0 or p[I_KDROOP] > 0.0 else p[I_PS]
    q1, q2 = valve_flows_at(xh, p1, p2, ps, p)
    if p[I_KU] > 0.0:  # (R5) null underlap: extra flows into chamber 1 and into chamber 2
        qa, qb = underlap_flows(xh, p1, p2, ps, p)
        q1 += qa
        q2 -= qb
    pr = p[I_PR]
    q_int = p[I_CTM] * (p1 - p2)
    q_rel1 = p[I_KRELIEF] * max(p1 - p[I_PRELIEF], 0.0)
    q_rel2 = p[I_KRELIEF] * max(p2 - p[I_PRELIEF], 0.0)
    beta1 = beta2 = p[I_BETA]
    if p[I_AIR] > 0.0:  # (R6) entrained air: the effective modulus falls with pressure
        beta1 = effective_bulk_modulus(p1, beta1, p[I_AIR])
        beta2 = effective_bulk_modulus(p2, beta2, p[I_AIR])
    # (P4)-(P5) continuity, seed eqs (2)-(3) plus relief flow
    dp1 = beta1 / v1 * (-a1 * v - q_int - p[I_CEM1] * (p1 - pr) + q1 - q_rel1)
    dp2 = beta2 / v2 * (a2 * v + q_int - p[I_CEM2] * (p2 - pr) - q2 - q_rel2)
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
def rk4_step(y: Vec, u: float, f: float, p: Vec, h: float, t: float = 0.0) -> None:
    """One classical RK4 step of length h [s] from time t [s], in place, inputs held (the
    ripple is evaluated at the stage times t, t + h/2, t + h/2, t + h)."""
    x, v, p1, p2, xv, w = y[0], y[1], y[2], y[3], y[4], y[5]
    a0, a1, a2, a3, a4, a5 = rhs(x, v, p1, p2, xv, w, u, f, p, t)
    hh = 0.5 * h
    th = t + hh
    b0, b1, b2, b3, b4, b5 = rhs(
        x + hh * a0, v + hh * a1, p1 + hh * a2, p2 + hh * a3, xv + hh * a4, w + hh * a5, u, f, p,
        th,
    )
    c0, c1, c2, c3, c4, c5 = rhs(
        x + hh * b0, v + hh * b1, p1 + hh * b2, p2 + hh * b3, xv + hh * b4, w + hh * b5, u, f, p,
        th,
    )
    d0, d1, d2, d3, d4, d5 = rhs(
        x + h * c0, v + h * c1, p1 + h * c2, p2 + h * c3, xv + h * c4, w + h * c5, u, f, p,
        t + h,
    )
    s = h / 6.0
    y[0] = x + s * (a0 + 2.0 * (b0 + c0) + d0)
    y[1] = v + s * (a1 + 2.0 * (b1 + c1) + d1)
    y[2] = p1 + s * (a2 + 2.0 * (b2 + c2) + d2)
    y[3] = p2 + s * (a3 + 2.0 * (b3 + c3) + d3)
    y[4] = xv + s * (a4 + 2.0 * (b4 + c4) + d4)
    y[5] = w + s * (a5 + 2.0 * (b5 + c5) + d5)


@njit(cache=True)
def integrate_period(
    y: Vec, u: float, f: float, p: Vec, period_s: float, substeps: int, t0: float = 0.0
) -> None:
    """Advance ``y`` in place over one control period starting at time ``t0`` [s] with
    ``substeps`` RK4 steps (ZOH)."""
    h = period_s / substeps
    for i in range(substeps):
        rk4_step(y, u, f, p, h, t0 + i * h)


@njit(cache=True)
def lag_update(z: float, y0: float, y1: float, a: float, c: float) -> float:
    """Exact step of tau z' = y - z over h for y linear from y0 to y1 (first-order hold):
    z1 = a (z0 - y0) + y1 - c (y1 - y0), a = exp(-h / tau), c = tau (1 - a) / h."""
    return a * (z - y0) + y1 - c * (y1 - y0)


@njit(cache=True)
def integrate_period_lagged(
    y: Vec, z: Vec, u: float, f: float, p: Vec, period_s: float, substeps: int, t0: float
) -> None:
    """:func:`integrate_period`, and the pressure transducers' first-order lag (time constant
    p[I_TAU_P] > 0) advanced alongside: ``z`` = [sensed P1, sensed P2, sensed supply], updated
    per RK4 substep by the exact solution for an input linear over the substep (R2)."""
    h = period_s / substeps
    tau = p[I_TAU_P]
    a = math.exp(-h / tau)
    c = tau * -math.expm1(-h / tau) / h
    ps0 = supply_pressure(y[4], y[2], y[3], p, t0)
    for i in range(substeps):
        p10 = y[2]
        p20 = y[3]
        rk4_step(y, u, f, p, h, t0 + i * h)
        ps1 = supply_pressure(y[4], y[2], y[3], p, t0 + (i + 1) * h)
        z[0] = lag_update(z[0], p10, y[2], a, c)
        z[1] = lag_update(z[1], p20, y[3], a, c)
        z[2] = lag_update(z[2], ps0, ps1, a, c)
        ps0 = ps1


def rhs_vector(y: Vec, u: float, f: float, p: Vec, t: float = 0.0) -> Vec:
    """The right-hand side as an array (for tests and scipy)."""
    return np.array(rhs(y[0], y[1], y[2], y[3], y[4], y[5], u, f, p, t))
