"""Physical estimates from the accepted batch-LS windows (docs/fdi.md, section B): the
chambers' fit (bulk modulus, flow gain), the three one-path leakage fits and the steadiest
of them, the force fit, and the slow averages the observer bank and the leakage scale use."""

import math
from collections import deque
from dataclasses import dataclass, field

from service.config import FdiConfig, ModelConfig
from service.fdi.bls import HYPOTHESES, WindowResult
from service.fdi.regressors import LEAK_SCALE


@dataclass(slots=True)
class Estimates:
    """Current physical estimates and their standard deviations (SI)."""

    bulk_modulus_pa: float
    bulk_modulus_sd: float
    flow_gain_factor: float
    flow_gain_sd: float
    leak: dict[str, float] = field(default_factory=dict)      # m^3/(s Pa), per hypothesis
    leak_sd: dict[str, float] = field(default_factory=dict)
    #: worst-case biases from the supply pressure's error (service/fdi/bls.py)
    leak_bias: dict[str, float] = field(default_factory=dict)
    #: per hypothesis, the fit's response to each other path's leakage (service/fdi/bls.py)
    leak_cross: dict[str, dict[str, float]] = field(default_factory=dict)
    bulk_modulus_bias: float = 0.0
    flow_gain_bias: float = 0.0
    best_leak: str = "I"
    mass_kg: float = math.nan
    damping_n_s_per_m: float = math.nan
    coulomb_n: float = math.nan
    force_n: float = math.nan
    accepted_windows: int = 0


def ratio_variance(theta: tuple[float, ...], sigma: tuple[float, ...], covariance: float) -> float:
    """Variance of theta[1] / theta[0] from the two estimates' standard deviations and
    covariance, to first order: d(q)/d(theta_1) = 1/theta_0, d(q)/d(theta_0) = -q/theta_0."""
    t0, t1 = theta[0], theta[1]
    s0, s1 = sigma[0], sigma[1]
    q = t1 / t0
    return max(s1 * s1 - 2.0 * q * covariance + q * q * s0 * s0, 0.0) / (t0 * t0)


class Identification:
    """The estimates and what they are judged on, updated once per batch-LS window."""

    def __init__(self, fdi: FdiConfig, model: ModelConfig) -> None:
        self.cfg = fdi
        self.model = model
        self.beta_n = model.bulk_modulus_pa.nominal
        self.pe_min = {"leak": fdi.bls.pe_min_leak, "chambers": fdi.bls.pe_min_chambers,
                       "force": fdi.bls.pe_min_force}
        self.est = Estimates(self.beta_n, math.inf, 1.0, math.inf,
                             dict.fromkeys(HYPOTHESES, model.internal_leakage_m3_per_s_pa.nominal),
                             dict.fromkeys(HYPOTHESES, math.inf),
                             dict.fromkeys(HYPOTHESES, 0.0))
        #: an isolated contamination is held in the model: the leakage fits are scaled by
        #: the current bulk modulus estimate (the slow average is the healthy one)
        self.beta_known = False
        #: the chambers' fit of the last window was accepted (not held from an earlier one)
        self.chambers_fresh = False
        #: slow averages of (theta_beta, theta_q, raw C_tm), held while a fault is suspected
        self.slow: tuple[float, float, float] | None = None
        #: the learnt window-to-window variance of k_q / k_qn about its slow average, and how
        #: many windows taught it (docs/fdi.md, "The valve gain's standard deviation")
        self.flow_gain_scatter_var = 0.0
        self._scatter_n = 0
        self._leak_scale = LEAK_SCALE
        #: since when the leakage hypotheses are judged (the window a leakage appeared in)
        self._leak_since: float | None = None
        self._leak_hist: dict[str, deque[float]] = {
            h: deque(maxlen=fdi.bls.leak_stability_windows) for h in HYPOTHESES}

    def healthy_pressure_parameters(self) -> tuple[float, float]:
        """(theta_beta, theta_q) of the healthy axis: the slow averages (held while a fault
        is suspected), the last window's where there are none yet. A leakage biases the
        window's own bulk-modulus fit low in the windows that straddle its onset (measured:
        57x low in one window at a 2 ms cycle), so what compensates a leakage must not take
        it from the window of its isolation."""
        if self.slow is not None and not self.beta_known:
            return self.slow[0], self.slow[1]
        e = self.est
        tb = e.bulk_modulus_pa / self.beta_n
        return tb, tb * e.flow_gain_factor

    def on_window(self, w: WindowResult, suspected: bool) -> None:
        """Take one window's fits; ``suspected``: a fault is suspected, so the slow averages
        must not learn it."""
        self._chambers(w)
        self._leakage(w)
        best = self.stable_hypothesis()
        self.est.best_leak = best if best is not None else w.best_leak
        self._force(w)
        ch = w.chambers
        if (ch.updated and ch.lambda_min >= self.pe_min["chambers"] and w.leak["I"].updated
                and not suspected):  # the slow estimates must not absorb a fault
            now = (ch.theta[0], ch.theta[1], w.leak["I"].theta[1])
            if self.slow is None:
                self.slow = now
            else:
                a = min(1.0, self.cfg.bls.hop_s / self.cfg.drift.drift_estimate_tau_s)
                self._learn_scatter(now, a)
                self.slow = tuple(s + a * (n - s) for s, n in zip(self.slow, now, strict=True))  # type: ignore[assignment]

    def _learn_scatter(self, now: tuple[float, float, float], a: float) -> None:
        """The healthy windows' scatter of the valve gain about its slow average: a
        cumulative mean of the squared deviations at first, exponentially weighted (the
        slow averages' ``a``) once it has more than 1/a windows."""
        assert self.slow is not None
        if now[0] <= 0.0 or self.slow[0] <= 0.0:
            return
        dev = now[1] / now[0] - self.slow[1] / self.slow[0]
        self._scatter_n += 1
        k = max(a, 1.0 / self._scatter_n)
        self.flow_gain_scatter_var += k * (dev * dev - self.flow_gain_scatter_var)

    def _chambers(self, w: WindowResult) -> None:
        e, ch = self.est, w.chambers
        self.chambers_fresh = False
        if ch.updated and ch.lambda_min >= self.pe_min["chambers"]:
            th_b, th_q = ch.theta
            if th_b > 0:
                self.chambers_fresh = True
                q = th_q / th_b
                e.bulk_modulus_pa = th_b * self.beta_n
                e.bulk_modulus_sd = ch.sigma[0] * self.beta_n
                e.flow_gain_factor = q
                # at least the scatter the healthy windows showed: the fit's own covariance
                # is too small on correlated noise and unmodelled flows (docs/fdi.md,
                # "The valve gain's standard deviation")
                e.flow_gain_sd = math.sqrt(max(ratio_variance(ch.theta, ch.sigma, ch.covariance),
                                               self.flow_gain_scatter_var))
                e.bulk_modulus_bias = ch.bias[0] * self.beta_n
                e.flow_gain_bias = (ch.bias[1] + abs(q) * ch.bias[0]) / th_b
                e.accepted_windows += 1

    def _leakage(self, w: WindowResult) -> None:
        e = self.est
        # F1 identifies beta C: divide by the slowly averaged beta (a leakage biases the
        # window's own beta fit low; a contamination is isolated on beta itself)
        beta_ref = (self.slow[0] * self.beta_n if self.slow is not None and not self.beta_known
                    else e.bulk_modulus_pa)
        scale = LEAK_SCALE * self.beta_n / max(beta_ref, 1.0)
        self._leak_scale = scale
        pe = self.pe_min["leak"]
        for h in HYPOTHESES:
            f = w.leak[h]
            if f.updated and f.lambda_min >= pe:
                e.leak[h] = f.theta[1] * scale
                e.leak_sd[h] = f.sigma[1] * scale
                e.leak_bias[h] = f.bias[1] * scale
                e.leak_cross[h] = dict(zip((o for o in HYPOTHESES if o != h), f.cross,
                                           strict=True))
        fully_after = self._leak_since is None or w.t_s - self.cfg.bls.window_s >= self._leak_since
        for h in HYPOTHESES:
            f = w.leak[h]
            if f.updated and f.lambda_min >= pe and fully_after:
                self._leak_hist[h].append(f.theta[1])  # raw: beta_hat jumps cancel out

    def internal_leak_rise(self) -> float:
        """How far the internal-leakage fit [m^3/(s Pa)] is above its slow average (the
        healthy value, held while a fault is suspected); 0 before there is one."""
        if self.slow is None:
            return 0.0
        return self.est.leak["I"] - self.slow[2] * self._leak_scale

    def _force(self, w: WindowResult) -> None:
        fo, e, m = w.force, self.est, self.model
        if fo.updated and fo.lambda_min >= self.pe_min["force"]:
            e.mass_kg = fo.theta[0] * m.mass_kg.nominal
            e.damping_n_s_per_m = fo.theta[1] * m.viscous_damping_n_s_per_m.nominal
            e.coulomb_n = fo.theta[2] * m.coulomb_friction_n.nominal
            e.force_n = fo.theta[3] * 100.0

    def stable_hypothesis(self) -> str | None:
        """The leakage hypothesis whose estimate is steadiest over the last windows
        (smallest std/|mean|): the true one fits every window with the same value, the
        wrong ones drift as the pressures' relative excursions change (docs/fdi.md)."""
        hist = self._leak_hist
        if any(len(hist[h]) < hist[h].maxlen for h in HYPOTHESES):  # type: ignore[operator]
            return None

        def cv(h: str) -> float:
            # scatter about a straight line (a ramping fault is steady in this sense too)
            a = hist[h]
            n = len(a)
            km = 0.5 * (n - 1)
            mean = sum(a) / n
            skk = n * (n * n - 1) / 12.0  # sum of (k - km)^2 over k = 0..n-1
            slope = sum((k - km) * x for k, x in enumerate(a)) / skk
            var = sum((x - mean - slope * (k - km)) ** 2 for k, x in enumerate(a)) / n
            return math.sqrt(var) / max(abs(mean), 1e-30)
        return min(HYPOTHESES, key=cv)

    def judge_leakage_from(self, t_s: float) -> None:
        """A leakage appeared in the window of ``t_s``: judge the hypotheses on windows
        from now on only."""
        self._leak_since = t_s
        for hist in self._leak_hist.values():
            hist.clear()

    def restart(self) -> None:
        """After a fault was cleared: the hypotheses are judged afresh (the estimates and the
        slow averages are kept)."""
        self._leak_since = None
        for hist in self._leak_hist.values():
            hist.clear()
