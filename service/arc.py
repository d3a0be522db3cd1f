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

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit  # explicit signatures: compiled (or loaded from cache) at import

from service.config import ArcConfig
from service.model import MIN_DROP_PA, N_THETA, TH_B, TH_BETA, TH_C, TH_D, TH_M, TH_Q, ScaledModel, land_drops
from service.trajectory import TrajectoryPoint


@dataclass(slots=True)
class Compensation:
    """Fault-compensating part of the controller (seed section 4, docs/accommodation.md)."""

    kind: str                    # "leakage", "air" or "water"
    theta_f: float = 0.0         # leakage: beta C_tm / (beta_n 1e-12), adapted
    theta_f_max: float = 0.0
    blend: float = 0.0           # 0 -> 1 over the hand-over ramp (bumpless start)
    blend_step: float = 1.0
    targets: tuple[float, float, float, float] | None = None  # (start, target) beta, q
    base: tuple[float, float, float, float] | None = None  # beta, q sets before narrowing
    band: float = 0.0
    recent: list[tuple[float, float]] = field(default_factory=list)  # accepted identifications


class ArcOutput(NamedTuple):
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
        # the projection sets in force (narrowed or moved by an accommodation)
        self._lower = self.lower.copy()
        self._upper = self.upper.copy()
        self._consts = np.array((
            model.abar, model.sc, model.beta_n, model.kq_n, model.a1, model.a2, model.vh1,
            model.vh2, model.cfg.position_limit_m, model.ps, model.pr, model.vc, cfg.k1_per_s,
            cfg.k2s, cfg.k3s, cfg.w3, 1.0 if cfg.alpha2_with_adaptation else 0.0))
        self.compensation: Compensation | None = None
        self.gamma_leak = 2.0
        self.u_r = 0.0
        self.u_n = 0.0
        self.frozen = False  # adaptation held (fault detected, not yet isolated)
        self.detuned = False  # gains reduced and adaptation held after an oscillation

    def detune(self, factor: float) -> None:
        """After an oscillation of the loop: k1, k2s and k3s multiplied by ``factor`` and the
        adaptation held for good (docs/controller.md, "Oscillation at run time")."""
        self._consts[12:15] *= factor
        self.detuned = True

    def set_supply_pressure(self, supply_pa: float) -> None:
        """The supply pressure of the flow functions from now on (service/supply.py)."""
        self._consts[9] = supply_pa

    # --- fault accommodation (seed Theorems 2 and 3, docs/accommodation.md) --------------
    def hold_adaptation(self, held: bool) -> None:
        """Hold (or release) the gradient adaptation: a fault detected but not isolated,
        the transient of a corrected reading."""
        self.frozen = held

    def estimates(self) -> np.ndarray:
        """A copy of the current parameter estimates."""
        return self.theta_hat.copy()

    def restore_estimates(self, theta: np.ndarray) -> None:
        """Go back to estimates taken earlier (:meth:`estimates`)."""
        self.theta_hat = theta

    def leakage_estimate_at_limit(self) -> bool:
        """The leakage compensation is fully in and its estimate sits at the maximum
        tolerable size (the fault is beyond what it can compensate)."""
        comp = self.compensation
        return (comp is not None and comp.kind == "leakage" and comp.blend >= 1.0
                and comp.theta_f >= comp.theta_f_max * 0.999)

    def start_leakage_compensation(self, theta_f0: float, theta_f_max: float, ramp_s: float,
                                   identified: tuple[float, float] | None = None,
                                   band: float = 0.25, adaptation_rate: float | None = None) -> None:
        """u_Ra = theta_4f Lambda / (theta_q G) with theta_4f adapted in [0, theta_f_max] at
        ``adaptation_rate`` (gamma_4f; default: the one in force). ``identified`` =
        (theta_beta, theta_q) from the batch LS: the two pressure estimates are carried
        there and kept within +-band (see _narrow)."""
        if adaptation_rate is not None:
            self.gamma_leak = adaptation_rate
        steps = max(1.0, ramp_s / self.period_s)
        base = self._sets()
        targets = self._narrow(*identified, band) if identified is not None else None
        self.compensation = Compensation("leakage", min(max(theta_f0, 0.0), theta_f_max),
                                         theta_f_max, 0.0, 1.0 / steps, targets, base, band)

    def _sets(self) -> tuple[float, float, float, float]:
        return (self._lower[TH_BETA], self._upper[TH_BETA], self._lower[TH_Q], self._upper[TH_Q])

    def track_identified(self, theta_beta: float, theta_q: float, weight: float) -> None:
        """Move the narrowed sets (and, once the hand-over is done, the estimates held in
        them) a fraction ``weight`` towards newer batch-LS values: the identification keeps
        improving after isolation (docs/accommodation.md, "Identified sets"). Values
        outside the set before narrowing are ignored (a window the PE test let through
        with a collapsed fit); the median of the last five accepted ones is followed."""
        comp = self.compensation
        if comp is None or comp.targets is None or comp.base is None or comp.blend < 1.0:
            return
        lo_b, hi_b, lo_q, hi_q = comp.base
        if not (lo_b <= theta_beta <= hi_b and lo_q <= theta_q <= hi_q):
            return
        comp.recent.append((theta_beta, theta_q))
        del comp.recent[:-5]
        mb = sorted(b for b, _ in comp.recent)[len(comp.recent) // 2]
        mq = sorted(q for _, q in comp.recent)[len(comp.recent) // 2]
        b0, q0, tb, tq = comp.targets
        tb += weight * (mb - tb)
        tq += weight * (mq - tq)
        comp.targets = (b0, q0, tb, tq)
        for i, t, lo, hi in ((TH_BETA, tb, lo_b, hi_b), (TH_Q, tq, lo_q, hi_q)):
            self._lower[i] = max(lo, t * (1.0 - comp.band))
            self._upper[i] = min(hi, t * (1.0 + comp.band))
        th = self.theta_hat.copy()
        th[TH_BETA] = min(max(th[TH_BETA], self._lower[TH_BETA]), self._upper[TH_BETA])
        th[TH_Q] = min(max(th[TH_Q], self._lower[TH_Q]), self._upper[TH_Q])
        self.theta_hat = th

    def _narrow(self, theta_beta: float, theta_q: float,
                band: float) -> tuple[float, float, float, float]:
        """Narrow the projection sets of theta_beta, theta_q to +-band around the identified
        values (clipped into the current sets) and return the hand-over targets. The gradient
        law alone lets this fast pair wander across its set under the unmodelled spool
        dynamics and the fault (docs/accommodation.md, "Identified sets")."""
        tb = min(max(theta_beta, self._lower[TH_BETA]), self._upper[TH_BETA])
        tq = min(max(theta_q, self._lower[TH_Q]), self._upper[TH_Q])
        for i, t in ((TH_BETA, tb), (TH_Q, tq)):
            self._lower[i] = max(self._lower[i], t * (1.0 - band))
            self._upper[i] = min(self._upper[i], t * (1.0 + band))
        b0, q0 = float(self.theta_hat[TH_BETA]), float(self.theta_hat[TH_Q])  # start where we are
        return b0, q0, tb, tq

    def start_contamination_compensation(self, air: bool, theta_beta0: float, kq_ratio: float,
                                         max_fraction: float, ramp_s: float,
                                         band: float = 0.25) -> None:
        """Theorem 3: theta_3f = theta_min (1 - theta_f) (air) or theta_max (1 + theta_f)
        (water), theta_f in [0, max_fraction]: the projection set of theta_beta and theta_q
        moves outside the healthy one, and the estimates are carried there in ``ramp_s``."""
        lo, hi = self.model.theta.lower, self.model.theta.upper
        for i in (TH_BETA, TH_Q):
            if air:
                self._lower[i], self._upper[i] = lo[i] * (1.0 - max_fraction), lo[i]
            else:
                self._lower[i], self._upper[i] = hi[i], hi[i] * (1.0 + max_fraction)
        base = self._sets()
        targets = self._narrow(theta_beta0, theta_beta0 * kq_ratio, band)
        steps = max(1.0, ramp_s / self.period_s)
        self.compensation = Compensation("air" if air else "water", 0.0, max_fraction, 0.0,
                                         1.0 / steps, targets, base, band)

    def stop_compensation(self) -> None:
        """Withdraw the compensation at once: healthy projection sets again."""
        self.compensation = None
        self._lower = self.lower.copy()
        self._upper = self.upper.copy()
        self.theta_hat = np.clip(self.theta_hat, self.lower, self.upper)

    def withdraw_compensation(self, ramp_s: float) -> None:
        """The fault has gone: blend the compensation out over ``ramp_s`` (leakage term to
        zero; contamination estimates carried back into the healthy sets), then stop."""
        comp = self.compensation
        if comp is None:
            return
        steps = max(1.0, ramp_s / self.period_s)
        if comp.kind == "leakage":
            self.compensation = Compensation("withdraw-leakage", comp.theta_f, comp.theta_f_max,
                                             1.0, -1.0 / steps)
            return
        b0, q0 = float(self.theta_hat[TH_BETA]), float(self.theta_hat[TH_Q])
        tb = min(max(b0, float(self.lower[TH_BETA])), float(self.upper[TH_BETA]))
        tq = min(max(q0, float(self.lower[TH_Q])), float(self.upper[TH_Q]))
        for i, (v0, t) in ((TH_BETA, (b0, tb)), (TH_Q, (q0, tq))):
            self._lower[i], self._upper[i] = min(v0, t, self.lower[i]), max(v0, t, self.upper[i])
        self.compensation = Compensation("withdraw", 0.0, 0.0, 0.0, 1.0 / steps, (b0, q0, tb, tq))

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
             periods: int = 1, adapt: bool = True) -> ArcOutput:
        """Command for this sample and one adaptation step of ``periods`` sample times
        (none when ``adapt`` is False, :attr:`frozen` is set or the command saturates)."""
        comp = self.compensation
        if comp is not None and comp.kind == "withdraw-leakage":
            comp.blend = max(0.0, comp.blend + comp.blend_step)
            if comp.blend <= 0.0:
                self.stop_compensation()
                comp = None
        elif comp is not None and comp.kind == "withdraw" and comp.blend >= 1.0:
            self.stop_compensation()
            comp = None
        if comp is not None and comp.kind != "withdraw-leakage" and comp.blend < 1.0:
            comp.blend = min(1.0, comp.blend + comp.blend_step)
            if comp.targets is not None:  # carry the estimates to the identified values
                th0 = self.theta_hat.copy()
                b0, q0, tb, tq = comp.targets
                th0[TH_BETA] = b0 + (tb - b0) * comp.blend
                th0[TH_Q] = q0 + (tq - q0) * comp.blend
                self.theta_hat = th0
        c = self.cfg
        lower, upper = self._lower, self._upper
        if comp is not None and comp.targets is not None and comp.blend < 1.0:
            # hand-over: the set moves with the carried estimates (no step at isolation)
            th = self.theta_hat
            lower, upper = lower.copy(), upper.copy()
            for i in (TH_BETA, TH_Q):
                lower[i], upper[i] = min(lower[i], th[i]), max(upper[i], th[i])
        leak = comp is not None and comp.kind in ("leakage", "withdraw-leakage")
        adapt_leak = comp is not None and comp.kind == "leakage"  # (frozen while withdrawing)
        theta_new = np.empty(N_THETA)
        u, z1, z2, z3, alpha2, alpha3, self.u_r, self.u_n, saturated, lam, adapted = _step(
            self._consts, self.theta_hat, ref.position_m, ref.velocity_m_per_s,
            ref.acceleration_m_per_s2, ref.jerk_m_per_s3, x1, x2, p1_pa, p2_pa,
            comp.blend * comp.theta_f if comp is not None and leak else 0.0, leak,
            c.adapt and adapt and not self.frozen and not self.detuned
            and abs(ref.velocity_m_per_s) >= c.adapt_min_speed_m_per_s,
            self.period_s * periods, self.gamma, lower, upper,
            theta_new)
        if adapted:
            self.theta_hat = theta_new
            if adapt_leak:
                assert comp is not None
                # seed eq. (22): theta_4f' = -gamma w3 z3 Lambda, projected into [0, max]
                dt = self.period_s * periods
                comp.theta_f = min(max(comp.theta_f - dt * self.gamma_leak * c.w3 * z3 * lam
                                       * comp.blend, 0.0), comp.theta_f_max)
        return ArcOutput(u, z1, z2, z3, alpha2, alpha3, saturated > 0.0)


@njit(
    "UniTuple(f8, 11)(f8[::1], f8[::1], f8, f8, f8, f8, f8, f8, f8, f8, f8, b1, b1, f8, "
    "f8[::1], f8[::1], f8[::1], f8[::1])",
    cache=True)
def _step(k: np.ndarray, th: np.ndarray, xd: float, vd: float, ad: float, jd: float, x1: float,
          x2: float, p1: float, p2: float, comp_theta: float, leak: bool, adapt: bool, dt: float,
          gamma: np.ndarray, lower: np.ndarray, upper: np.ndarray,
          th_new: np.ndarray) -> tuple[float, ...]:
    """Compiled body of :meth:`ArcController.step` (C1-C6 with service/model.py's model).

    ``k`` = (Abar, S_c, beta_n, k_qn, A1, A2, V_h1, V_h2, position limit, Ps, Pr, v_c, k1,
    k2s, k3s, w3); (xd, vd, ad, jd) the reference and its derivatives; ``comp_theta`` the
    blended leakage estimate theta_4f when ``leak`` (u_Ra, seed eq. 21). The adapted
    estimates go to ``th_new`` (projected: clipped into [lower, upper]) when ``adapt`` and
    the command is not saturated. Returns (u, z1, z2, z3, alpha2, alpha3, u_Ra, u_N,
    saturated, Lambda, adapted), the flags as 0.0/1.0."""
    abar, sc, beta_n, kq_n, a1, a2 = k[0], k[1], k[2], k[3], k[4], k[5]
    vh1, vh2, lim, ps, pr, vc = k[6], k[7], k[8], k[9], k[10], k[11]
    k1, k2s, k3s, w3 = k[12], k[13], k[14], k[15]
    z1 = x1 - xd
    z2 = x2 - vd + k1 * z1
    x2eq_dot = ad - k1 * (x2 - vd)
    sf = math.tanh(x2 / vc)
    dsf = (1.0 - sf * sf) / vc
    alpha2 = th[TH_M] * x2eq_dot + th[TH_B] * x2 + th[TH_C] * sf - th[TH_D] - k2s * z2
    da_dx1 = -k2s * k1
    da_dx2 = -th[TH_M] * k1 + th[TH_B] + th[TH_C] * dsf - k2s
    pl = (p1 - abar * p2) / sc
    z3 = pl - alpha2
    x2dot_hat = (pl - th[TH_B] * x2 - th[TH_C] * sf + th[TH_D]) / th[TH_M]
    alpha2_dt = th[TH_M] * (jd + k1 * ad) + k2s * (ad + k1 * vd)
    alpha2_dot = da_dx1 * x2 + da_dx2 * x2dot_hat + alpha2_dt
    if k[16] > 0.0 and adapt:
        # d alpha2/d theta_hat . theta_hat' (the estimates' own motion; unprojected)
        alpha2_dot -= (gamma[0] * x2eq_dot * x2eq_dot + gamma[1] * x2 * x2 + gamma[2] * sf * sf
                       + gamma[3]) * z2
    xc = min(max(x1, -lim), lim)
    v1 = vh1 + a1 * xc
    v2 = vh2 - a2 * xc
    fv = beta_n * (a1 / v1 + abar * a2 / v2) / sc
    alpha3 = th[TH_BETA] * fv * x2 + alpha2_dot - z2 / w3 - k3s * z3
    lam = 0.0
    comp_term = 0.0
    if leak:  # Lambda: PLbar' per unit theta_4f, beta_n 1e-12 (1/V1 + Abar/V2)(P1 - P2) / S_c
        lam = beta_n * 1e-12 * (1.0 / v1 + abar / v2) * (p1 - p2) / sc
        comp_term = comp_theta * lam
    d1, d2 = land_drops(alpha3 + comp_term >= 0.0, p1, p2, ps, pr)
    g = beta_n * kq_n * (math.sqrt(max(d1, MIN_DROP_PA)) / v1
                         + abar * math.sqrt(max(d2, MIN_DROP_PA)) / v2) / sc
    u_r = comp_term / (th[TH_Q] * g)
    alpha3 += comp_term
    u_free = alpha3 / (th[TH_Q] * g)
    u = min(max(u_free, -1.0), 1.0)
    saturated = u != u_free
    adapted = adapt and not saturated
    if adapted:
        # discontinuous projection in discrete time: clip into [lower, upper]
        tau0, tau1, tau2, tau3 = x2eq_dot * z2, x2 * z2, sf * z2, -z2
        tau4, tau5 = w3 * fv * x2 * z3, -w3 * g * u * z3
        for i, tv in ((0, tau0), (1, tau1), (2, tau2), (3, tau3), (4, tau4), (5, tau5)):
            th_new[i] = min(max(th[i] - dt * gamma[i] * tv, lower[i]), upper[i])
    return (u, z1, z2, z3, alpha2, alpha3, u_r, u_free - u_r, 1.0 if saturated else 0.0, lam,
            1.0 if adapted else 0.0)
