"""Per-sample fault monitor: regressors -> batch LS -> ARSR residuals -> sensor checks ->
single-fault decision, for both threshold variants at once (docs/fdi.md).

Both variants run the same detectors: the ARSR residuals of P1, P2 and the velocity, the
batch-LS component test (an estimate leaving its healthy set), the one-channel pressure
step on the variant's own reconstructions, the stuck and the drift checks; after a
detection both isolate with the batch-LS signatures. Only the residuals' thresholds differ:
``adaptive``: reconstructions on the current estimates, thresholds narrowed by the
batch-LS confidence; ``fixed``: reconstructions on the nominal parameters, worst-case
thresholds from the full uncertainty sets (the seed's robust strawman). Each decision
records which detector raised its first alarm and when each detector first did
(:attr:`Decision.first_alarm_s`), so the thresholds can be compared on their own.
"""

import logging
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from dbc.messages import DetectedClass, IsolatedFault
from service.config import FdiConfig, ModelConfig
from service.fdi import arsr as A
from service.fdi import kernels as K
from service.fdi import regressors as G
from service.fdi.bls import HYPOTHESES, WindowedLeastSquares, WindowResult
from service.fdi.sensors import DriftCheck, StuckCheck

log = logging.getLogger(__name__)

CLASS_OF: dict[IsolatedFault, DetectedClass] = {
    IsolatedFault.NONE: DetectedClass.NONE,
    IsolatedFault.INTERNAL_LEAKAGE: DetectedClass.LEAKAGE,
    IsolatedFault.CONTAMINATION_AIR: DetectedClass.CONTAMINATION,
    IsolatedFault.CONTAMINATION_WATER: DetectedClass.CONTAMINATION,
    IsolatedFault.EXTERNAL_LEAKAGE_1: DetectedClass.EXTERNAL_LEAKAGE,
    IsolatedFault.EXTERNAL_LEAKAGE_2: DetectedClass.EXTERNAL_LEAKAGE,
    IsolatedFault.P1_SENSOR_BIAS: DetectedClass.SENSOR,
    IsolatedFault.P2_SENSOR_BIAS: DetectedClass.SENSOR,
    IsolatedFault.POSITION_SENSOR_DRIFT: DetectedClass.SENSOR,
    IsolatedFault.P1_SENSOR_STUCK: DetectedClass.SENSOR,
    IsolatedFault.P2_SENSOR_STUCK: DetectedClass.SENSOR,
    IsolatedFault.POSITION_SENSOR_BIAS: DetectedClass.SENSOR,
    IsolatedFault.POSITION_SENSOR_STUCK: DetectedClass.SENSOR,
    IsolatedFault.VALVE_GAIN_LOSS: DetectedClass.VALVE,
    IsolatedFault.UNKNOWN: DetectedClass.UNKNOWN,
}
STUCK = (IsolatedFault.POSITION_SENSOR_STUCK, IsolatedFault.P1_SENSOR_STUCK,
         IsolatedFault.P2_SENSOR_STUCK)
#: a leakage is significant but which one is not settled yet (detect, do not isolate)
LEAK_PENDING = IsolatedFault.UNKNOWN
#: faults isolated on the chambers' fit (bulk modulus, flow gain)
PARAMETER_FAULTS = frozenset((IsolatedFault.CONTAMINATION_AIR, IsolatedFault.CONTAMINATION_WATER,
                              IsolatedFault.VALVE_GAIN_LOSS))
_NONE = IsolatedFault.NONE
_DRIFT = IsolatedFault.POSITION_SENSOR_DRIFT
LEAK_FAULT = {"I": IsolatedFault.INTERNAL_LEAKAGE, "E1": IsolatedFault.EXTERNAL_LEAKAGE_1,
              "E2": IsolatedFault.EXTERNAL_LEAKAGE_2}


@dataclass(frozen=True, slots=True)
class FdiStatus:
    """What the service reports (FAULT_STATUS / FAULT_ESTIMATE)."""

    alarm: bool = False
    detected_class: DetectedClass = DetectedClass.NONE
    isolated: IsolatedFault = IsolatedFault.NONE
    size: float = 0.0
    detection_time_s: float | None = None
    isolation_time_s: float | None = None


@dataclass(slots=True)
class Estimates:
    """Current physical estimates and their standard deviations (SI)."""

    bulk_modulus_pa: float
    bulk_modulus_sd: float
    flow_gain_factor: float
    flow_gain_sd: float
    leak: dict[str, float] = field(default_factory=dict)      # m^3/(s Pa), per hypothesis
    leak_sd: dict[str, float] = field(default_factory=dict)
    best_leak: str = "I"
    mass_kg: float = math.nan
    damping_n_s_per_m: float = math.nan
    coulomb_n: float = math.nan
    force_n: float = math.nan
    accepted_windows: int = 0


#: the detectors (what :meth:`Decision.detect` is told raised an alarm)
DETECTORS = ("residual", "component", "jump", "stuck", "drift")


class Decision:
    """Single-fault decision of one variant: first detection, then isolation, latched."""

    def __init__(self, timeout_s: float, quiet_until_s: float = -math.inf) -> None:
        self.timeout_s = timeout_s
        self.quiet_until_s = quiet_until_s  # after a withdrawal: let the loop settle first
        self.status = FdiStatus()
        #: the detector that raised the detection (one of DETECTORS), None before
        self.detected_by: str | None = None
        #: per detector, the time of its first alarm (outside quiet periods)
        self.first_alarm_s: dict[str, float] = {}

    def detect(self, t_s: float, by: str) -> None:
        if t_s < self.quiet_until_s:
            return
        if by not in self.first_alarm_s:
            self.first_alarm_s[by] = t_s
        if self.status.detection_time_s is None:
            self.detected_by = by
            self.status = FdiStatus(True, DetectedClass.UNKNOWN, IsolatedFault.NONE, 0.0, t_s, None)

    def isolate(self, t_s: float, fault: IsolatedFault, size: float) -> None:
        if t_s < self.quiet_until_s:
            return
        s = self.status
        if s.isolated not in (IsolatedFault.NONE, IsolatedFault.UNKNOWN):
            if s.isolated is fault:
                self.status = FdiStatus(True, s.detected_class, fault, size, s.detection_time_s,
                                        s.isolation_time_s)
            return
        det = s.detection_time_s if s.detection_time_s is not None else t_s
        self.status = FdiStatus(True, CLASS_OF[fault], fault, size, det, t_s)

    def tick(self, t_s: float) -> None:
        s = self.status
        if (s.detection_time_s is not None and s.isolated is IsolatedFault.NONE
                and t_s - s.detection_time_s > self.timeout_s):
            self.status = FdiStatus(True, DetectedClass.UNKNOWN, IsolatedFault.UNKNOWN, 0.0,
                                    s.detection_time_s, t_s)


def _samples(duration_s: float, period_s: float) -> int:
    return max(1, round(duration_s / period_s))


class FaultMonitor:
    def __init__(self, fdi: FdiConfig, model: ModelConfig, period_s: float) -> None:
        self.cfg = fdi
        self.m = model
        self.period_s = period_s
        self.a1, self.a2 = model.area_head_m2, model.area_rod_m2
        self.beta_n = model.bulk_modulus_pa.nominal
        self.kq_n = model.flow_gain_m3_per_s_sqrt_pa.nominal
        self.spool = G.SpoolModel(fdi.valve_omega_rad_per_s, fdi.valve_damping, period_s)
        self.builder = G.RegressorBuilder(
            a1=self.a1, a2=self.a2, vh1=model.volume_head_m3, vh2=model.volume_rod_m3,
            ps=model.supply_pressure_pa, pr=model.return_pressure_pa, beta_n=self.beta_n,
            kq_n=self.kq_n, mass_n=model.mass_kg.nominal,
            damping_n=model.viscous_damping_n_s_per_m.nominal,
            coulomb_n=model.coulomb_friction_n.nominal, force_scale_n=100.0,
            vc=model.coulomb_smoothing_m_per_s, lam=fdi.filter_rad_per_s, period_s=period_s)
        self.bls_pe = {"leak": fdi.pe_min_leak, "chambers": fdi.pe_min_chambers,
                       "force": fdi.pe_min_force}
        self.bls = WindowedLeastSquares(_samples(fdi.window_s, period_s),
                                        _samples(fdi.force_window_s, period_s),
                                        _samples(fdi.hop_s, period_s),
                                        self.bls_pe, fdi.covariance_inflation,
                                        (self.a1, self.a2))
        # the service runs the variant it reports; evaluation runs both side by side
        self.variants = ("adaptive", "fixed") if fdi.compare_variants else (fdi.variant,)
        # the reconstructions of all variants: P1, P2 and the velocity (service/fdi/arsr.py)
        self.pstate = A.fresh(len(self.variants), 2)
        self.vstate = A.fresh(len(self.variants))
        self._pgains = A.gains(fdi.arsr_gain_per_s, period_s, fdi.pressure_noise_band_pa,
                               fdi.persistence_samples)
        self._vgains = A.gains(fdi.velocity_arsr_gain_per_s, period_s,
                               fdi.velocity_noise_band_m_per_s, fdi.persistence_samples)
        self.decision = {v: Decision(fdi.isolation_timeout_s) for v in self.variants}
        self.stuck = StuckCheck(fdi.stuck_samples)
        self.drift = tuple(DriftCheck(_samples(fdi.drift_window_s, period_s),
                                      _samples(fdi.drift_baseline_tau_s, period_s),
                                      _samples(fdi.drift_baseline_min_s, period_s),
                                      _samples(fdi.drift_rate_window_s, period_s))
                           for _ in range(2))
        self.drift_mean: float | None = None
        self._drift_since: float | None = None
        self.est = Estimates(self.beta_n, math.inf, 1.0, math.inf,
                             dict.fromkeys(HYPOTHESES, model.internal_leakage_m3_per_s_pa.nominal),
                             dict.fromkeys(HYPOTHESES, math.inf))
        self.window: WindowResult | None = None
        self._component_streak: tuple[IsolatedFault, int, float] = (IsolatedFault.NONE, 0, 0.0)
        #: the first window of the current run of abnormal windows (any candidate)
        self._abnormal_since: float | None = None
        #: of the current streak of one parameter-fault candidate, the windows that count
        #: for its isolation: wholly after the first abnormal window, chambers' fit
        #: accepted in it
        self._fresh_windows = 0
        self._chambers_fresh = False
        self._leak_active = False
        self._candidate = IsolatedFault.NONE
        self._clear_streak = 0
        #: per variant, the one-channel step being confirmed (channel, fault, size, since)
        self._jump: list[tuple[int, IsolatedFault, float, float] | None] = [None] * len(self.variants)
        self._jumps_pending = False
        #: the index of the reported variant (fdi.variant) in ``variants``
        self._report = self.variants.index(fdi.variant)
        #: the last confirmed one-channel step of the reported variant (fault, size [Pa],
        #: time [s]), latched or not
        self.last_jump: tuple[IsolatedFault, float, float] | None = None
        self._slow: tuple[float, float, float] | None = None
        self._leak_since: float | None = None
        self._leak_hist: dict[str, deque[float]] = {
            h: deque(maxlen=fdi.leak_stability_windows) for h in HYPOTHESES}
        self.samples = 0
        self._quiet_after_gap = False
        self._last_decisions: dict[str, str] = {}
        beta_max = model.bulk_modulus_pa.max
        dq = model.flow_uncertainty_fraction * self.kq_n * math.sqrt(model.rated_pressure_drop_pa)
        ev = fdi.velocity_error_bound_m_per_s
        mm, bv = model.mass_kg, model.viscous_damping_n_s_per_m
        mc = np.zeros(A.N_MODEL)
        mc[[A.M_A1, A.M_A2, A.M_VH1, A.M_VH2, A.M_PS, A.M_PR]] = (
            self.a1, self.a2, model.volume_head_m3, model.volume_rod_m3,
            model.supply_pressure_pa, model.return_pressure_pa)
        mc[[A.M_BM, A.M_C1, A.M_C2]] = (beta_max, beta_max * (dq + self.a1 * ev),
                                        beta_max * (dq + self.a2 * ev))
        # velocity channel: nominal force equation, and the bound of its error from the sets
        mc[[A.M_MASS, A.M_B, A.M_FC, A.M_VC]] = (
            mm.nominal, bv.nominal, model.coulomb_friction_n.nominal,
            model.coulomb_smoothing_m_per_s)
        mc[A.M_DM] = max(mm.max - mm.nominal, mm.nominal - mm.min) / mm.min
        mc[A.M_DB] = bv.max - bv.min
        mc[A.M_DC] = (model.coulomb_friction_n.max + max(abs(model.lumped_force_n.min),
                                                         abs(model.lumped_force_n.max))
                      + model.force_uncertainty_n)
        mc[A.M_MMIN] = mm.min
        self._model_consts = mc
        self._coef = np.array([self._variant_coefficients(v) for v in self.variants])
        self._drift_consts = np.array((G.C_ZB1, G.C_BB1, G.C_QB1, G.C_DB1, G.C_ZB2, G.C_BB2,
                                       G.C_QB2, G.C_DB2, self.beta_n * self.a1,
                                       self.beta_n * self.a2), dtype=np.float64)

    # --- parameter state -------------------------------------------------------------
    def _widths(self, variant: str) -> tuple[float, float, float, float, float]:
        """(w_beta, w_q, w_ctm, w_cem1, w_cem2) as relative beta/q and absolute leak widths."""
        m = self.m
        b, q = m.bulk_modulus_pa, m.flow_gain_m3_per_s_sqrt_pa
        wb_full = max(b.max - b.nominal, b.nominal - b.min) / b.nominal
        wq_full = max(b.max * q.max, b.nominal * q.nominal - b.min * q.min) / (b.nominal * q.nominal) - 1.0
        wl = (m.internal_leakage_m3_per_s_pa.max, m.external_leakage_1_m3_per_s_pa.max,
              m.external_leakage_2_m3_per_s_pa.max)
        e = self.est
        if variant == "fixed" or e.accepted_windows == 0:
            return wb_full, max(wq_full, 0.0), wl[0], wl[1], wl[2]
        k = self.cfg.k_sigma
        wb = min(wb_full, max(k * e.bulk_modulus_sd / self.beta_n, 0.03))
        wq = min(wq_full, max(k * e.flow_gain_sd, 0.03))
        wlk = [min(w, max(k * e.leak_sd[h], 0.1 * w)) for w, h in zip(wl, HYPOTHESES, strict=True)]
        return wb, wq, wlk[0], wlk[1], wlk[2]

    def _on_window(self, w: WindowResult) -> None:
        _c, e = self.cfg, self.est
        ch = w.chambers
        self._chambers_fresh = False
        if ch.updated and ch.lambda_min >= self.bls_pe["chambers"]:
            th_b, th_q = ch.theta
            if th_b > 0:
                self._chambers_fresh = True
                e.bulk_modulus_pa = th_b * self.beta_n
                e.bulk_modulus_sd = ch.sigma[0] * self.beta_n
                e.flow_gain_factor = th_q / th_b
                e.flow_gain_sd = max(ch.sigma[1], ch.sigma[0]) / th_b * 0.1 + 0.005
                e.accepted_windows += 1
        # F1 identifies beta C: divide by the slowly averaged beta (a leakage biases the
        # window's own beta fit low; a contamination is isolated on beta itself)
        beta_ref = self._slow[0] * self.beta_n if self._slow is not None else e.bulk_modulus_pa
        scale = G.LEAK_SCALE * self.beta_n / max(beta_ref, 1.0)
        for h in HYPOTHESES:
            f = w.leak[h]
            if f.updated and f.lambda_min >= self.bls_pe["leak"]:
                e.leak[h] = f.theta[1] * scale
                e.leak_sd[h] = f.sigma[1] * scale
        fully_after = self._leak_since is None or w.t_s - self.cfg.window_s >= self._leak_since
        for h in HYPOTHESES:
            f = w.leak[h]
            if f.updated and f.lambda_min >= self.bls_pe["leak"] and fully_after:
                self._leak_hist[h].append(f.theta[1])  # raw: beta_hat jumps cancel out
        best = self._stable_hypothesis()
        e.best_leak = best if best is not None else w.best_leak
        fo = w.force
        if fo.updated and fo.lambda_min >= self.bls_pe["force"]:
            mm = self.m
            e.mass_kg = fo.theta[0] * mm.mass_kg.nominal
            e.damping_n_s_per_m = fo.theta[1] * mm.viscous_damping_n_s_per_m.nominal
            e.coulomb_n = fo.theta[2] * mm.coulomb_friction_n.nominal
            e.force_n = fo.theta[3] * 100.0
        self._coef[:] = [self._variant_coefficients(v) for v in self.variants]
        suspected = self._drift_since is not None or self.alarmed
        if (ch.updated and ch.lambda_min >= self.bls_pe["chambers"] and w.leak["I"].updated
                and not suspected):  # the slow estimates must not absorb a fault
            now = (ch.theta[0], ch.theta[1], w.leak["I"].theta[1])
            if self._slow is None:
                self._slow = now
            else:
                a = min(1.0, self.cfg.hop_s / self.cfg.drift_estimate_tau_s)
                self._slow = tuple(s + a * (n - s) for s, n in zip(self._slow, now, strict=True))  # type: ignore[assignment]
        self._component_alarm(w.t_s)

    def _stable_hypothesis(self) -> str | None:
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

    def _component_candidate(self) -> tuple[IsolatedFault, float]:
        c, e, m = self.cfg, self.est, self.m
        if e.accepted_windows == 0:
            return IsolatedFault.NONE, 0.0
        k, marg = c.k_sigma, c.relative_margin
        limits = {"I": m.internal_leakage_m3_per_s_pa.max, "E1": m.external_leakage_1_m3_per_s_pa.max,
                  "E2": m.external_leakage_2_m3_per_s_pa.max}
        over = [h for h in HYPOTHESES if (e.leak[h] - k * e.leak_sd[h]) * (1.0 - marg) > limits[h]]
        # abnormal only if at least two of the three one-path fits leave their healthy sets:
        # a healthy C_tm at its 5e-13 maximum projects onto the E1 fit at about 2.2e-13,
        # just above C_em1's 2e-13, and onto the others inside their sets (docs/fdi.md)
        if len(over) < 2:
            over = []
        if over and not self._leak_active:
            # a leakage appeared: judge the hypotheses on windows from now on only
            self._leak_active = True
            self._leak_since = self.window.t_s if self.window is not None else 0.0
            for hist in self._leak_hist.values():
                hist.clear()
        if over:
            h = self._stable_hypothesis()
            if h is None or h not in over:
                return LEAK_PENDING, 0.0
            return LEAK_FAULT[h], e.leak[h]
        b = m.bulk_modulus_pa
        if e.bulk_modulus_pa + k * e.bulk_modulus_sd < b.min * (1.0 - marg):
            return IsolatedFault.CONTAMINATION_AIR, e.bulk_modulus_pa
        if e.bulk_modulus_pa - k * e.bulk_modulus_sd > b.max * (1.0 + marg):
            return IsolatedFault.CONTAMINATION_WATER, e.bulk_modulus_pa
        q = m.flow_gain_m3_per_s_sqrt_pa
        if e.flow_gain_factor + k * e.flow_gain_sd < q.min / q.nominal * (1.0 - marg):
            return IsolatedFault.VALVE_GAIN_LOSS, e.flow_gain_factor
        return IsolatedFault.NONE, 0.0

    def _component_alarm(self, t_s: float) -> None:
        fault, size = self._component_candidate()
        self._candidate = fault
        self._clear_streak = self._clear_streak + 1 if fault is IsolatedFault.NONE else 0
        prev, count, _ = self._component_streak
        count = count + 1 if (fault is prev and fault is not IsolatedFault.NONE) else (
            1 if fault is not IsolatedFault.NONE else 0)
        self._component_streak = (fault, count, size)
        since = t_s if self._abnormal_since is None else self._abnormal_since
        self._abnormal_since = None if fault is IsolatedFault.NONE else since
        clean = self._fresh_windows if fault is prev and fault in PARAMETER_FAULTS else 0
        if (fault in PARAMETER_FAULTS and self._chambers_fresh
                and t_s - self.cfg.window_s >= since - 1e-9):
            clean += 1
        self._fresh_windows = clean
        if fault is LEAK_PENDING:
            if count >= self.cfg.component_persistence:
                for d in self.decision.values():
                    d.detect(t_s, "component")
            return
        if count >= self.cfg.component_persistence:
            for d in self.decision.values():
                d.detect(t_s, "component")
            if fault in PARAMETER_FAULTS and clean < self.cfg.component_persistence:
                # a window that straddles a change fits neither model: right after a
                # leakage step the chambers' fit gives any bulk modulus (down to 0.1 % of
                # nominal) or flow gain. Such a fault is isolated only on fresh fits of
                # windows lying wholly after the first abnormal one (docs/fdi.md,
                # "Windows straddling a change"); detected it is already
                return
            for d in self.decision.values():
                if d.status.detection_time_s is not None:
                    d.isolate(t_s, fault, size)

    # --- per sample ------------------------------------------------------------------
    def step(self, t_s: float, x: float, p1: float, p2: float, v: float, u_applied: float,
             periods: int = 1) -> None:
        """One sample; ``u_applied`` is the valve command in force from now on (0 when the
        node holds the spool at centre), ``periods`` the sample times since the last
        sample (> 1 after lost frames: the reconstructions restart here)."""
        self.samples += 1
        if self._quiet_after_gap:
            self._quiet_after_gap = False
            for d in self.decision.values():
                d.quiet_until_s = max(d.quiet_until_s, t_s + self.cfg.restart_quiet_s)
        b, bls, sp = self.builder, self.bls, self.spool
        slot = bls.slot()
        xv = K.front(x, p1, p2, v, u_applied, periods, sp.state, sp.k, b.consts, b.h1, b.h2,
                     b.started, b.matrix, b.stack, bls.buf, slot)
        if periods > 1:  # the reconstructions cannot be propagated over the gap
            self.reset_residuals()
        w = bls.advance(t_s)
        if w is not None:
            for name, reason in w.decisions.items():
                if self._last_decisions.get(name, "")[:6] != reason[:6]:  # updated <-> held
                    log.info("batch LS %s at t=%.3f s: %s", name, t_s, reason)
            self._last_decisions = w.decisions
            self.window = w
            self._on_window(w)
        moving = abs(v) > 5e-3
        slow = self._slow
        drift_on = self.est.accepted_windows > 0 and moving and slow is not None
        th_b, th_q, c_i = slow if slow is not None else (1.0, 1.0, 0.0)
        st, (d1, d2) = self.stuck, self.drift
        flags, stuck, n1, n2 = K.back(
            x, p1, p2, v, xv, self._model_consts, self._coef, self.pstate, self.vstate,
            self._pgains, self._vgains, self.cfg.jump_threshold_pa, st.last, st.count,
            st.samples, moving, drift_on, bls.buf[slot], th_b, th_q, c_i, self._drift_consts,
            d1.state, d1.ring, d2.state, d2.ring, d1.rate_window, d1.min_baseline)
        if flags & A.ALARMS:
            for i, variant in enumerate(self.variants):
                if (flags >> (2 * i)) & 3:
                    self.decision[variant].detect(t_s, "residual")
        if self._jumps_pending or flags & A.JUMP_FLAG:
            self._jump_check(t_s)
        if stuck >= 0:
            for d in self.decision.values():
                d.detect(t_s, "stuck")
                d.isolate(t_s, STUCK[stuck], (x, p1, p2)[stuck])
        if drift_on:
            self._drift_decision(t_s, None if math.isnan(n1) else n1,
                                 None if math.isnan(n2) else n2)
        for d in self.decision.values():
            d.tick(t_s)

    def _variant_coefficients(self, variant: str) -> tuple[float, ...]:
        """(beta, k_q, C_tm, C_em1, C_em2, w_beta, w_q, w_ctm, w_cem1, w_cem2) for a variant:
        recomputed when a batch-LS window is accepted, constant in between."""
        m, e = self.m, self.est
        if variant == "adaptive" and e.accepted_windows:
            # the estimates projected into the healthy sets (the seed's projection): a fault
            # outside them cannot be absorbed into the model the residuals compare with
            b, q = m.bulk_modulus_pa, m.flow_gain_m3_per_s_sqrt_pa
            beta = min(max(e.bulk_modulus_pa, b.min), b.max)
            kq = self.kq_n * min(max(e.flow_gain_factor, q.min / q.nominal), q.max / q.nominal)
            ctm = cem1 = cem2 = 0.0
            if e.best_leak == "I":
                ctm = min(max(e.leak["I"], 0.0), m.internal_leakage_m3_per_s_pa.max)
            elif e.best_leak == "E1":
                cem1 = min(max(e.leak["E1"], 0.0), m.external_leakage_1_m3_per_s_pa.max)
            elif e.best_leak == "E2":
                cem2 = min(max(e.leak["E2"], 0.0), m.external_leakage_2_m3_per_s_pa.max)
        else:
            beta, kq = self.beta_n, self.kq_n
            ctm, cem1, cem2 = m.internal_leakage_m3_per_s_pa.nominal, 0.0, 0.0
        return (beta, kq, ctm, cem1, cem2, *self._widths(variant))

    def channels(self, variant: str) -> tuple[float, float, bool, float, float, bool,
                                                float, float, bool]:
        """(residual, threshold, alarm) of P1, P2 and the velocity of one variant."""
        i = self.variants.index(variant)
        c1, c2, cv = self.pstate[i, 0], self.pstate[i, 1], self.vstate[i]
        return (float(c1[A.RES]), float(c1[A.THR]), bool(c1[A.ALARM]), float(c2[A.RES]),
                float(c2[A.THR]), bool(c2[A.ALARM]), float(cv[A.RES]), float(cv[A.THR]),
                bool(cv[A.ALARM]))

    def _jump_check(self, t_s: float) -> None:
        """A step in one pressure reading only: that sensor's bias (size = the jump), seen
        by each variant in its own reconstructions.

        Confirmed over ``jump_confirm_s``: the other channel's residual must stay inside
        its threshold and the stepping channel must not keep stepping (a contamination
        makes both channels' innovations grow, sample after sample)."""
        c = self.cfg
        for i, variant in enumerate(self.variants):
            chans = self.pstate[i]
            pending = self._jump[i]
            decision = self.decision[variant]
            if pending is not None:
                idx, fault, size, since = pending
                me, other = chans[idx], chans[1 - idx]
                if (abs(other[A.RES]) > other[A.THR]
                        or abs(me[A.JUMP]) > c.jump_other_ratio * abs(size)):
                    self._jump[i] = None
                elif t_s - since >= c.jump_confirm_s:
                    decision.isolate(t_s, fault, size)
                    if i == self._report:
                        self.last_jump = (fault, size, t_s)
                    self._jump[i] = None
                continue
            j1, j2 = float(chans[0, A.JUMP]), float(chans[1, A.JUMP])
            for idx, fault, mine, others in ((0, IsolatedFault.P1_SENSOR_BIAS, j1, j2),
                                              (1, IsolatedFault.P2_SENSOR_BIAS, j2, j1)):
                if abs(mine) > c.jump_threshold_pa and abs(others) < c.jump_other_ratio * abs(mine):
                    decision.detect(t_s, "jump")
                    self._jump[i] = (idx, fault, mine, t_s)
                    break
        self._jumps_pending = any(j is not None for j in self._jump)

    def _drift_decision(self, t_s: float, m1: float | None, m2: float | None) -> None:
        """Position-drift check on both chambers' velocity-consistency deviations (None:
        not armed): a drifting position reading biases both chambers' velocity alike; a
        leakage biases them with opposite signs (docs/fdi.md, signature table)."""
        quiet = self._candidate is _NONE and not self.alarmed
        lim = self.cfg.drift_threshold_m_per_s
        if m1 is not None and m2 is not None and max(abs(m1), abs(m2)) > 0.5 * lim:
            quiet = False  # a drift building up must not be learnt as baseline
        if m1 is None or m2 is None:
            if quiet:
                for dc in self.drift:
                    dc.learn()
            return
        mean = 0.5 * (m1 + m2)
        self.drift_mean = mean
        consistent = min(abs(m1), abs(m2)) > lim and m1 * m2 > 0 and abs(m1 - m2) < 0.5 * abs(mean)
        if not consistent or self._candidate is not _NONE:
            self._drift_since = None
            if not consistent and quiet:
                for dc in self.drift:
                    dc.learn()
            return
        if self._drift_since is None:
            self._drift_since = t_s
        if t_s - self._drift_since >= self.cfg.drift_confirm_s:
            for d in self.decision.values():
                if d.status.isolated is _DRIFT:
                    continue  # keep the size identified at isolation (the reading may be
                    # corrected since: what is left is not the drift)
                d.detect(t_s, "drift")
                d.isolate(t_s, _DRIFT, mean)

    @property
    def alarmed(self) -> bool:
        """Some variant's decision has an alarm raised."""
        for d in self.decision.values():  # noqa: SIM110 (per sample: any() of a generator is slower)
            if d.status.alarm:
                return True
        return False

    @property
    def jump_pending(self) -> bool:
        """A one-channel pressure step is being confirmed (in the reported variant)."""
        return self._jump[self._report] is not None

    def drift_rate(self) -> float | None:
        """Rate [m/s] of a drifting position reading over the newest samples, from both
        chambers' checks; None while they are not armed."""
        r1, r2 = self.drift[0].rate(), self.drift[1].rate()
        return None if r1 is None or r2 is None else 0.5 * (r1 + r2)

    def drift_estimate(self) -> tuple[float, float] | None:
        """(rate [m/s], offset built up over the drift window [m]) of a drifting position
        reading, from both chambers' checks; None while they are not armed."""
        rate = self.drift_rate()
        s1, s2 = self.drift[0].integral(), self.drift[1].integral()
        if rate is None or s1 is None or s2 is None:
            return None
        return rate, 0.5 * (s1 + s2) * self.period_s

    def restart_drift_windows(self) -> None:
        """After the position reading was corrected: fresh windows, same baseline."""
        for d in self.drift:
            d.reset()

    def fault_cleared(self) -> bool:
        """The isolated component fault is no longer supported by the batch-LS estimates
        (no component candidate for ``clear_windows`` consecutive windows)."""
        return self._clear_streak >= self.cfg.clear_windows

    def restart(self, t_s: float) -> None:
        """After a fault was cleared: a fresh decision (single-fault hypothesis anew), quiet
        for ``restart_quiet_s`` while the loop settles, and fresh reconstructions."""
        quiet = t_s + self.cfg.restart_quiet_s
        self.decision = {v: Decision(self.cfg.isolation_timeout_s, quiet) for v in self.variants}
        for d in self.drift:
            d.reset()
        # the slow averages (and the drift baselines built on them) were held while the
        # fault was suspected: they are kept
        self._component_streak = (IsolatedFault.NONE, 0, 0.0)
        self._abnormal_since = None
        self._fresh_windows = 0
        self._leak_active = False
        self._leak_since = None
        self._clear_streak = 0
        for hist in self._leak_hist.values():
            hist.clear()
        self.reset_residuals()

    def restart_after_gap(self) -> None:
        """After a communication outage (no samples for longer than the sensor timeout):
        every per-sample estimator starts afresh, the batch-LS windows included (they must
        not fit across the gap). Estimates, baselines and decisions are kept; the first
        window comes ``force_window_s`` after the restart, and no new detection is raised
        for ``restart_quiet_s`` from the first sample after the gap (the loop re-acquires
        the trajectory: transients the model does not cover)."""
        self.reset_residuals()
        self.restart_drift_windows()
        self._quiet_after_gap = True  # decisions quiet while the loop re-acquires
        self.builder.started[0] = 0.0
        self.spool.state[:] = 0.0  # the node held the spool at centre
        self.bls.restart()

    def reset_residuals(self) -> None:
        """Restart the state reconstructions (after a sensor reading was corrected)."""
        self.pstate[:] = A.fresh(*self.pstate.shape[:-1])
        self.vstate[:] = A.fresh(*self.vstate.shape[:-1])

    def status(self, variant: str = "adaptive") -> FdiStatus:
        return self.decision[variant].status
