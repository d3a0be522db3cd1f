"""The isolation rules of the signature table (docs/fdi.md, sections B, S and I): which
fault a pattern of estimates and velocity inconsistencies points to, and when it is
confirmed (the one-channel pressure step: ``pressure_steps.py``). Each rule tells the
variants' decisions what it saw."""

import math
from collections.abc import Iterable

import numpy as np

from dbc.catalogue import Parameter, faults_where
from dbc.messages import IsolatedFault
from service.config import FdiConfig, ModelConfig
from service.fdi.bls import HYPOTHESES
from service.fdi.decision import Decision, Detector
from service.fdi.identification import Estimates, Identification
from service.fdi.observers import (
    HYPOTHESIS_COLS,
    OUT_EST,
    OUT_RSS,
    OUT_UNIT_VAR,
    SENSOR_HYPOTHESES,
    ObserverBank,
)

#: a leakage is significant but which one is not settled yet (detect, do not isolate)
LEAK_PENDING = IsolatedFault.UNKNOWN
#: faults isolated on the chambers' fit (bulk modulus, flow gain)
PARAMETER_FAULTS = (faults_where(moves=Parameter.BULK_MODULUS)
                    | faults_where(moves=Parameter.FLOW_GAIN))
#: the leakage hypotheses of the batch LS and the faults they stand for
LEAK_FAULT = {"I": IsolatedFault.INTERNAL_LEAKAGE, "E1": IsolatedFault.EXTERNAL_LEAKAGE_1,
              "E2": IsolatedFault.EXTERNAL_LEAKAGE_2}
#: the batch-LS hypothesis of each leakage fault
LEAK_HYPOTHESIS = {fault: h for h, fault in LEAK_FAULT.items()}
#: the stuck check's channels (position, P1, P2) and the faults they stand for
STUCK = (IsolatedFault.POSITION_SENSOR_STUCK, IsolatedFault.P1_SENSOR_STUCK,
         IsolatedFault.P2_SENSOR_STUCK)
_NONE = IsolatedFault.NONE
_DRIFT = IsolatedFault.POSITION_SENSOR_DRIFT
_COMPONENT, _OBSERVER = Detector.COMPONENT, Detector.OBSERVER
#: a restarted observer bank takes no sample for this long (SensorIsolation.restart)
SETTLE_S = 0.2
#: a leakage path is the bank's clear choice when its rss is below this share of the next
LEAK_MARGIN = 0.9
#: the faults of the bank's sensor hypotheses (drift, P1 bias, P2 bias)
SENSOR_FAULTS = (_DRIFT, IsolatedFault.P1_SENSOR_BIAS, IsolatedFault.P2_SENSOR_BIAS)


class ComponentIsolation:
    """Component faults from the batch-LS estimates leaving their healthy sets with
    confidence, for ``component_persistence`` windows in a row (docs/fdi.md, section B)."""

    def __init__(self, fdi: FdiConfig, model: ModelConfig) -> None:
        self.cfg = fdi
        self.model = model
        #: the supply pressure is measured (else its set widens the flow sets)
        self.supply_measured = True
        #: an isolated leakage is held in the model: no chambers' parameter is a candidate
        #: beside it (see candidate_of)
        self.known_leak = False
        #: the isolated fault the models hold (None: none): it clears only on evidence as
        #: strong as what raised it (see gone)
        self.known: IsolatedFault | None = None
        #: the leakage fits are above their own sets (see candidate_of): no drift decided
        self.leak_suspected = False
        #: the candidate of the last window (NONE: every estimate inside its set)
        self.candidate = _NONE
        #: the observer bank's best-fitting leakage path ("I", "E1", "E2"; None: no clear
        #: one), set by the monitor before each window (SensorIsolation.best_leak)
        self.bank_leak: str | None = None
        self._leak_active = False
        self._streak = (_NONE, 0)  # (candidate, windows in a row)
        #: the first window of the current run of abnormal windows (any candidate)
        self._abnormal_since: float | None = None
        #: of the current streak of one parameter-fault candidate, the windows that count
        #: for its isolation: wholly after the first abnormal window, chambers' fit
        #: accepted in it
        self._fresh_windows = 0
        self._clear_streak = 0

    def candidate_of(self, ident: Identification, t_s: float) -> tuple[IsolatedFault, float]:
        """(fault, size) the estimates point to after the window of ``t_s``."""
        c, e, m = self.cfg, ident.est, self.model
        if e.accepted_windows == 0:
            return _NONE, 0.0
        k, marg = c.bls.k_sigma, c.bls.relative_margin
        limits = {"I": m.internal_leakage_m3_per_s_pa.max, "E1": m.external_leakage_1_m3_per_s_pa.max,
                  "E2": m.external_leakage_2_m3_per_s_pa.max}
        low = [(e.leak[h] - k * e.leak_sd[h] - e.leak_bias[h]) * (1.0 - marg) for h in HYPOTHESES]
        over = [h for h, lo in zip(HYPOTHESES, low, strict=True)
                if lo > self.healthy_fit_max(e, h, limits)]
        # (two fits above their own sets and the internal-leakage fit risen by more than
        # C_tm's whole healthy set above its slow average: a leakage is building up; not a
        # candidate, but the observer bank decides no drift: a growing leakage moves the
        # chambers' flow residuals before it leaves these bounds. Two fits above their own
        # sets alone is the standing state of many healthy axes, whose leakages of several
        # paths add up; docs/fdi.md)
        self.leak_suspected = (sum(lo > limits[h] for h, lo in zip(HYPOTHESES, low,
                                                                   strict=True)) >= 2
                               and ident.internal_leak_rise() > limits["I"])
        # abnormal only if at least two of the three one-path fits leave their healthy sets:
        # a healthy C_tm at its 5e-13 maximum projects onto the E1 fit at about 2.2e-13,
        # just above C_em1's 2e-13, and onto the others inside their sets (docs/fdi.md)
        if len(over) < 2:
            over = []
        if over and not self._leak_active:
            # a leakage appeared: judge the hypotheses on windows from now on only
            self._leak_active = True
            ident.judge_leakage_from(t_s)
        if over:
            h = ident.stable_hypothesis()
            if h is not None and self.bank_leak is not None and self.bank_leak in over:
                # the chambers' flow residuals separate the paths, which F1 cannot (its
                # three leakage regressors are dependent): the observer bank's best-fitting
                # leakage hypothesis decides among the fits that left their sets
                h = self.bank_leak
            leak = (LEAK_PENDING, 0.0) if h is None or h not in over else (LEAK_FAULT[h],
                                                                           e.leak[h])
            # (with a leakage in the chambers the fits of their bulk modulus and flow gain
            # are confounded with it: a leakage of 5e-12 alone moves the bulk modulus
            # estimate to 74 MPa, far below its set. A known leakage therefore stays the
            # candidate, its size refreshed; a second fault of the fluid or the valve is
            # not isolated beside it, docs/fdi.md, "After the first fault")
            return leak
        if self.known_leak:  # (and while a known leakage goes away: its fits settle first)
            return _NONE, 0.0
        return self._parameter_candidate(e)

    @staticmethod
    def healthy_fit_max(e: Estimates, h: str, limits: dict[str, float]) -> float:
        """The largest value the one-path fit of ``h`` reads with every path's leakage
        inside its healthy set at once: its own maximum plus the other paths' maxima
        through the fit's responses to them (docs/fdi.md, "Healthy leakages together")."""
        cross = e.leak_cross.get(h, {})
        return limits[h] + sum(max(0.0, m) * limits[j] for j, m in cross.items())

    def _parameter_candidate(self, e: Estimates) -> tuple[IsolatedFault, float]:
        """(fault, size) of a chambers' parameter (bulk modulus, flow gain) leaving its set
        with confidence; (NONE, 0) if none does."""
        k, marg, m = self.cfg.bls.k_sigma, self.cfg.bls.relative_margin, self.model
        b = m.bulk_modulus_pa
        wide = k * e.bulk_modulus_sd + e.bulk_modulus_bias
        if e.bulk_modulus_pa + wide < b.min * (1.0 - marg):
            return IsolatedFault.CONTAMINATION_AIR, e.bulk_modulus_pa
        if e.bulk_modulus_pa - wide > b.max * (1.0 + marg):
            return IsolatedFault.CONTAMINATION_WATER, e.bulk_modulus_pa
        q = m.flow_gain_m3_per_s_sqrt_pa
        if (e.flow_gain_factor + k * e.flow_gain_sd + e.flow_gain_bias
                < q.min / q.nominal * (1.0 - marg)):
            return IsolatedFault.VALVE_GAIN_LOSS, e.flow_gain_factor
        return _NONE, 0.0

    def on_window(self, t_s: float, ident: Identification,
                  decisions: Iterable[Decision]) -> None:
        """The persistence rules after the window of ``t_s``; detects and isolates."""
        fault, size = self.candidate_of(ident, t_s)
        self.candidate = fault
        gone = fault is _NONE and (self.known is None or self.gone(ident.est, self.known))
        self._clear_streak = self._clear_streak + 1 if gone else 0
        prev, count = self._streak
        count = count + 1 if (fault is prev and fault is not _NONE) else (
            1 if fault is not _NONE else 0)
        self._streak = (fault, count)
        since = t_s if self._abnormal_since is None else self._abnormal_since
        self._abnormal_since = None if fault is _NONE else since
        clean = self._fresh_windows if fault is prev and fault in PARAMETER_FAULTS else 0
        if (fault in PARAMETER_FAULTS and ident.chambers_fresh
                and t_s - self.cfg.bls.window_s >= since - 1e-9):
            clean += 1
        self._fresh_windows = clean
        persistence = self.cfg.bls.component_persistence
        if count < persistence:
            return
        decisions = list(decisions)
        if fault in PARAMETER_FAULTS and clean < persistence:
            # a window that straddles a change fits neither model: right after a leakage
            # step the chambers' fit gives any bulk modulus (down to 0.1 % of nominal) or
            # flow gain. Such a fault is raised only on fresh fits of windows lying wholly
            # after the first abnormal one (docs/fdi.md, "Windows straddling a change"):
            # on the evidence that isolates it, since a detection never isolated ends in a
            # safe stop
            return
        for d in decisions:
            d.detect(t_s, _COMPONENT, fault)
        if fault is LEAK_PENDING:
            return
        for d in decisions:
            if d.status.detection_time_s is not None:
                d.isolate(t_s, fault, size)

    def gone(self, e: Estimates, fault: IsolatedFault) -> bool:
        """The held fault's estimate is back inside its healthy set with the confidence that
        isolated it outside: the bound on the other side of the estimate (the estimate plus
        its k-sigma width and bias, the relative margin the other way) is inside the set.
        Not candidate any more is weaker evidence: a fit whose width grows (the supply
        unmeasured, less excitation) stops being confidently outside with its estimate
        unchanged, and that is no sign the fault went (docs/fdi.md, "Clearing")."""
        k, marg, m = self.cfg.bls.k_sigma, self.cfg.bls.relative_margin, self.model
        hypothesis = LEAK_HYPOTHESIS.get(fault)
        if hypothesis is not None:
            limits = {"I": m.internal_leakage_m3_per_s_pa.max,
                      "E1": m.external_leakage_1_m3_per_s_pa.max,
                      "E2": m.external_leakage_2_m3_per_s_pa.max}
            high = ((e.leak[hypothesis] + k * e.leak_sd[hypothesis] + e.leak_bias[hypothesis])
                    * (1.0 + marg))
            return high <= self.healthy_fit_max(e, hypothesis, limits)
        b, q = m.bulk_modulus_pa, m.flow_gain_m3_per_s_sqrt_pa
        wide = k * e.bulk_modulus_sd + e.bulk_modulus_bias
        if fault is IsolatedFault.CONTAMINATION_AIR:
            return e.bulk_modulus_pa - wide >= b.min * (1.0 - marg)
        if fault is IsolatedFault.CONTAMINATION_WATER:
            return e.bulk_modulus_pa + wide <= b.max * (1.0 + marg)
        if fault is IsolatedFault.VALVE_GAIN_LOSS:
            return (e.flow_gain_factor - k * e.flow_gain_sd - e.flow_gain_bias
                    >= q.min / q.nominal * (1.0 - marg))
        return True

    def fault_cleared(self) -> bool:
        """The held fault gone (:meth:`gone`) for ``clear_windows`` consecutive windows."""
        return self._clear_streak >= self.cfg.decision.clear_windows

    def restart(self) -> None:
        """After a fault was cleared: judge afresh."""
        self._streak = (_NONE, 0)
        self._abnormal_since = None
        self._fresh_windows = 0
        self._leak_active = False
        self._clear_streak = 0


def drift_from_crossing(integral_m: float, deviation: float, level: float, since_s: float,
                        tau_s: float) -> tuple[float, float]:
    """(rate [m/s], offset [m]) of a rate step d seen through an exponential window of
    ``tau_s``, from its deviation now, the level it passed ``since_s`` ago and its integral
    since then. With dev = d (1 - exp(-s/tau)) the integral from the onset to s is
    d s - tau dev; counted only from the crossing of ``level`` at s = delta it is
    I = d (s - delta) - tau (dev - level). So the offset built up since the onset is
    O = d s = I + tau dev + (d delta - tau level), and d = (I + tau (dev - level)) / since_s
    exactly, whatever delta is."""
    rate = (integral_m + tau_s * (deviation - level)) / since_s
    delta = -tau_s * math.log(1.0 - level / rate) if level * rate > 0 and abs(rate) > abs(level) else 0.0
    return rate, rate * (since_s + delta)


class SensorIsolation:
    """The observer bank's decision (docs/fdi.md, section S, "The observer bank"): each
    sensor hypothesis' estimate (drift rate, P1 bias, P2 bias) is compared with its own
    healthy baseline; a deviation beyond the hypothesis' threshold is a candidate, and the
    hypothesis that fits the data best (least residual sum of squares, the leakage
    hypotheses included) is the one isolated, once it has been the best significant one for
    ``drift_confirm_s``."""

    def __init__(self, fdi: FdiConfig, bank: ObserverBank) -> None:
        self.cfg = fdi
        self.bank = bank
        n = len(SENSOR_HYPOTHESES)
        self.base = np.zeros(n)
        self.var = np.zeros(n)
        self.learnt = 0
        self.floor = np.array((fdi.drift.drift_threshold_m_per_s, fdi.observers.bias_threshold_pa,
                               fdi.observers.bias_threshold_pa))
        #: thresholds in force (m/s, Pa, Pa): the floors, or ``k_sigma`` times the healthy
        #: scatter each estimate showed about its baseline, if larger (updated as it learns)
        self.threshold = self.floor.copy()
        self._min_learnt = max(1, round(fdi.drift.drift_baseline_min_s / bank.period_s))
        self._baseline_samples = max(1, round(fdi.drift.drift_baseline_tau_s / bank.period_s))
        self._armed_samples = max(1, round(0.5 * bank.tau_s / bank.period_s))  # half a window
        #: the deviations of the last armed sample (None: not armed)
        self.deviation: np.ndarray | None = None
        #: the hypothesis being confirmed (None: none)
        self.best: int | None = None
        #: the drift deviation integrated while it is building up [m], and since when
        self._drift_integral_m = 0.0
        self.building_since_s: float | None = None
        #: the level the deviation passed then (half its threshold, with its sign) [m/s]
        self._building_level = 0.0
        self._skip = 0
        #: the bank took this sample (outside the null region)
        self.fresh = False
        self._best_samples = 0
        self._taken = 0

    @property
    def suspected(self) -> bool:
        """Some estimate is beyond half its threshold: the slow estimates must not learn."""
        d = self.deviation
        return d is not None and bool(np.any(np.abs(d) > 0.5 * self.threshold))

    @property
    def _window_ready(self) -> bool:
        """The bank's window holds half a window of samples and some estimate."""
        return (self.bank.samples >= self._armed_samples
                and not math.isnan(self.bank.out[OUT_EST]))

    @property
    def armed(self) -> bool:
        return self.learnt >= self._min_learnt and self._window_ready

    def drift_rate(self) -> float | None:
        """The drift deviation [m/s] (None: not armed, or the bank took no sample this
        time: at rest it holds still, and what it holds is no new evidence)."""
        d = self.deviation
        return float(d[0]) if d is not None and self.armed and self.fresh else None

    def bias(self, channel: int) -> float | None:
        """The P1 (channel 0) or P2 (1) bias deviation [Pa] (None: not armed, or no sample
        taken this time)."""
        d = self.deviation
        return float(d[1 + channel]) if d is not None and self.armed and self.fresh else None

    def drift_estimate(self, t_s: float) -> tuple[float, float] | None:
        """(rate [m/s], offset built up [m]) of a drift that began as a step of the rate
        (None: not armed; docs/fdi.md, "Identification of a drift")."""
        dev = self.drift_rate()
        if dev is None:
            return None
        since = self.building_since_s
        offset = self._drift_integral_m + self.bank.tau_s * dev
        if since is None or t_s <= since:
            return dev, offset
        return drift_from_crossing(self._drift_integral_m, dev, self._building_level,
                                   t_s - since, self.bank.tau_s)

    def restart(self) -> None:
        """A fresh window (baselines kept), from ``SETTLE_S`` on: a corrected reading steps,
        and the step's transient through the velocity observer and the regressor filter
        (time constant 20 ms) would stay in the window for several ``tau``."""
        self.bank.restart()
        self._skip = max(1, round(SETTLE_S / self.bank.period_s))
        self.deviation = None
        self.best = None
        self._drift_integral_m = 0.0

    def best_leak(self) -> str | None:
        """The leakage path whose hypothesis fits the bank's window best, when it fits
        clearly better (residual sum of squares below ``LEAK_MARGIN`` of the next)."""
        rss = self.bank.out[OUT_RSS + 1 + len(SENSOR_HYPOTHESES):
                            OUT_RSS + 1 + len(HYPOTHESIS_COLS)]
        if not self._window_ready or np.any(np.isnan(rss)):
            return None
        order = np.argsort(rss)
        if rss[order[0]] > LEAK_MARGIN * rss[order[1]]:
            return None
        return ("I", "E1", "E2")[int(order[0])]

    def take(self) -> bool:
        """Whether the bank takes this sample (False while a restart settles)."""
        if self._skip == 0:
            return True
        self._skip -= 1
        if self._skip == 0:
            self.bank.restart()
        return False

    def _learn(self, est: np.ndarray) -> None:
        self.learnt += 1
        a = max(1.0 / self.learnt, 1.0 / self._baseline_samples)
        d = est - self.base
        if self.learnt > 1:
            self.var += a * (d * d - self.var)
            self.threshold = np.maximum(self.floor, self.cfg.bls.k_sigma * np.sqrt(self.var))
        self.base += a * d

    def _follow_drift(self, t_s: float, dev: np.ndarray, thr: np.ndarray) -> None:
        """Whether a drift is building (above half its threshold), since when, and the
        offset it built up since."""
        building = abs(dev[0]) > 0.5 * thr[0]
        if building and self.building_since_s is None:
            self.building_since_s = t_s
            self._building_level = math.copysign(0.5 * float(thr[0]), float(dev[0]))
        elif not building:
            self.building_since_s = None
        self._drift_integral_m = self._drift_integral_m + dev[0] * self.bank.period_s if building else 0.0

    def _best_hypothesis(self, dev: np.ndarray, leak_suspected: bool) -> int | None:
        """The hypothesis that explains the most. A deviation dev of hypothesis h from its
        baseline explains dev^2 / u_h of the residual sum of squares (u_h: the unit
        variance, the inverse Gram's diagonal at h's column), so the hypotheses are
        compared on their departures from the healthy axis, not on how well their columns
        fit its model error; significant or not (a bias still building up must not lose to
        a weaker hypothesis past its threshold). While a leakage builds up the leakage
        hypotheses compete with the biases on the fit and the drift does not (docs/fdi.md,
        "The observer bank"). None: no candidate."""
        rss = self.bank.out[OUT_RSS + 1:OUT_RSS + 1 + len(HYPOTHESIS_COLS)]
        n_sensor = len(SENSOR_HYPOTHESES)
        best: int | None = None
        if leak_suspected:
            best_rss = np.inf
            for h in range(1, len(HYPOTHESIS_COLS)):
                if rss[h] < best_rss:
                    best, best_rss = h, float(rss[h])
            return best
        unit = self.bank.out[OUT_UNIT_VAR:OUT_UNIT_VAR + n_sensor]
        explained = dev * dev / unit
        if np.any(np.isnan(explained)):
            return None
        best = int(np.argmax(explained))
        if best != int(np.argmin(rss[:n_sensor])):
            return None  # the deviations and the fits disagree: no candidate
        return best

    def decide(self, t_s: float, candidate: IsolatedFault, alarmed: bool,
               decisions: Iterable[Decision], leak_suspected: bool = False) -> None:
        """One sample of the bank's fits; ``candidate``: the component test's, ``alarmed``:
        some decision has an alarm raised, ``leak_suspected``: two leakage fits are above
        their own sets (no drift is decided then: an internal leakage that builds up fits
        the drift hypothesis first, docs/fdi.md)."""
        taken = self.bank.samples
        self.fresh = taken != self._taken
        self._taken = taken
        if not self.fresh:
            # at rest the window holds still: no new evidence, but a drift goes on building
            if self.deviation is not None and self._drift_integral_m != 0.0:
                self._drift_integral_m += float(self.deviation[0]) * self.bank.period_s
            return
        if not self._window_ready:
            return
        est = self.bank.out[OUT_EST:OUT_EST + len(SENSOR_HYPOTHESES)].copy()
        if self.learnt < self._min_learnt:
            if candidate is _NONE and not alarmed:
                self._learn(est)
            return
        dev = est - self.base
        self.deviation = dev
        thr = self.threshold
        self._follow_drift(t_s, dev, thr)
        if candidate is _NONE and not alarmed and not np.any(np.abs(dev) > thr):
            self._learn(est)
        significant = np.abs(dev) > thr
        best = self._best_hypothesis(dev, leak_suspected)
        n_sensor = len(SENSOR_HYPOTHESES)
        if (best is None or best >= n_sensor or not significant[best]
                or candidate is not _NONE):
            self.best = None
            return
        if best != self.best:
            self.best, self._best_samples = best, 0
        self._best_samples += 1
        if self._best_samples * self.bank.period_s < self.cfg.drift.drift_confirm_s:
            return  # (samples the bank took: a dwell does not confirm)
        fault = SENSOR_FAULTS[best]
        for d in decisions:
            if d.status.isolated is fault:
                continue  # keep the size identified at isolation (the reading may be
                # corrected since: what is left is not the fault)
            d.detect(t_s, _OBSERVER, fault)
            d.isolate(t_s, fault, float(dev[best]))
