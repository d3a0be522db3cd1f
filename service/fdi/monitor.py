"""Per-sample fault monitor: regressors -> batch LS -> ARSR residuals -> sensor checks ->
single-fault decision, for both threshold variants at once (docs/fdi.md).

Both variants run the same detectors: the ARSR residuals of P1, P2 and the velocity, the
batch-LS component test (an estimate leaving its healthy set), the one-channel pressure
step on the variant's own reconstructions, the stuck check and the observer bank; after a
detection both isolate with the batch-LS signatures. Only the residuals' thresholds differ:
``adaptive``: reconstructions on the current estimates, thresholds narrowed by the
batch-LS confidence; ``fixed``: reconstructions on the nominal parameters, worst-case
thresholds from the full uncertainty sets (the seed's robust strawman); ``learnt``: the
adaptive reconstructions, their alarms from CUSUMs on the departures from the learnt
normal behaviour (service/fdi/normal_behaviour.py, docs/normal_behaviour.md). Each decision
records which detector raised its first alarm and when each detector first did
(:attr:`Decision.first_alarm_s`), so the thresholds can be compared on their own.

The parts: ``identification`` (the estimates from the windows), ``isolation`` (the rules
of the signature table), ``decision`` (one variant's latched decision); the numerics are
two compiled calls per sample (``kernels``).
"""

import logging
import math

import numpy as np

from dbc.catalogue import Parameter, faults_where
from dbc.messages import IsolatedFault
from service.config import FdiConfig, ModelConfig
from service.fdi import arsr, kernels, regressors
from service.fdi.bls import HYPOTHESES, WindowedLeastSquares, WindowResult
from service.fdi.decision import Decision, Detector, FdiStatus
from service.fdi.identification import Estimates, Identification
from service.fdi.isolation import STUCK, ComponentIsolation, SensorIsolation
from service.fdi.normal_behaviour import (
    BlockConsumer,
    BlockFeed,
    NormalBehaviourDetector,
    blocks_for,
)
from service.fdi.null_shift import NullShiftCheck
from service.fdi.observers import ObserverBank, bank_step
from service.fdi.pressure_steps import PressureStep, PressureStepCheck
from service.fdi.residual_constants import residual_model_constants
from service.fdi.sensors import StuckCheck
from service.supply import SupplyInForce

log = logging.getLogger(__name__)

_RESIDUAL, _STUCK = Detector.RESIDUAL, Detector.STUCK
_NULL_SHIFT = IsolatedFault.VALVE_NULL_SHIFT
LEAK_FAULTS = faults_where(moves=Parameter.LEAKAGE)
#: faults the reconstructions hold once isolated (their estimates leave the healthy sets)
MODEL_FAULTS = faults_where(held_in_model=True)
CONTAMINATIONS = faults_where(moves=Parameter.BULK_MODULUS)
FLOW_GAIN_FAULTS = faults_where(moves=Parameter.FLOW_GAIN)
#: the variants on the current estimates (learnt: the adaptive reconstructions, its alarms
#: from the learnt normal behaviour's CUSUMs instead of the worst-case thresholds)
_ADAPTIVE = ("adaptive", "learnt")


def _samples(duration_s: float, period_s: float) -> int:
    return max(1, round(duration_s / period_s))


class FaultMonitor:
    def __init__(self, fdi: FdiConfig, model: ModelConfig, period_s: float) -> None:
        self.cfg = fdi
        self.ident = Identification(fdi, model)  # first: it holds the model (``m``)
        self.spool = regressors.SpoolModel(fdi.regressors.valve_omega_rad_per_s,
                                           fdi.regressors.valve_damping, period_s)
        self.builder = regressors.RegressorBuilder(
            a1=model.area_head_m2, a2=model.area_rod_m2, vh1=model.volume_head_m3,
            vh2=model.volume_rod_m3, ps=model.supply_pressure_pa, pr=model.return_pressure_pa,
            beta_n=self.beta_n, kq_n=self.kq_n, mass_n=model.mass_kg.nominal,
            damping_n=model.viscous_damping_n_s_per_m.nominal,
            coulomb_n=model.coulomb_friction_n.nominal, force_scale_n=100.0,
            vc=model.coulomb_smoothing_m_per_s, lam=fdi.regressors.filter_rad_per_s, period_s=period_s,
            beta_max=model.bulk_modulus_pa.max, kq_max=model.flow_gain_m3_per_s_sqrt_pa.max)
        self.bls = WindowedLeastSquares(_samples(fdi.bls.window_s, period_s),
                                        _samples(fdi.bls.force_window_s, period_s),
                                        _samples(fdi.bls.hop_s, period_s), self.ident.pe_min,
                                        fdi.bls.covariance_inflation,
                                        (model.area_head_m2, model.area_rod_m2))
        # the service runs the variant it reports; evaluation runs them side by side
        self.variants: tuple[str, ...] = (fdi.variant,)
        if fdi.compare_variants:
            learnt = ("learnt",) if fdi.normal_behaviour is not None else ()
            self.variants = ("adaptive", "fixed", *learnt)
        # a start is like a restart: no new alarm for restart_quiet_s while the loop comes
        # from rest onto the trajectory and the estimators leave their initial values
        self.decision = {v: Decision(fdi.decision.isolation_timeout_s, fdi.decision.restart_quiet_s)
                         for v in self.variants}
        self.components = ComponentIsolation(fdi, model)
        self.steps = PressureStepCheck(fdi, len(self.variants), self.variants.index(fdi.variant))
        self.stuck = StuckCheck(fdi.stuck.stuck_samples)
        self.null_shift = NullShiftCheck(fdi.null_shift, model, period_s)
        self.rec = self._residuals(fdi, model, period_s)
        self.sensors = SensorIsolation(fdi, ObserverBank(
            fdi.observers.observer_tau_s, period_s, fdi.regressors.filter_rad_per_s, model.area_head_m2,
            model.area_rod_m2, self.beta_n, self.kq_n, model.supply_pressure_pa,
            model.return_pressure_pa, fdi.observers.observer_null_opening))
        self.supply_measured = False
        #: the isolated fault held in the model (None: the healthy model)
        self.known: IsolatedFault | None = None
        self.window: WindowResult | None = None
        self._quiet_after_gap = False
        self._late_until_s = -math.inf
        self._last_decisions: dict[str, str] = {}
        #: the blocks of one variant's residuals and who takes them (None: nobody)
        self.layer: BlockFeed | None = None
        if "learnt" in self.variants:
            self.attach_blocks(NormalBehaviourDetector(fdi, model, period_s), "learnt", period_s)

    @property
    def m(self) -> ModelConfig:
        return self.ident.model

    @property
    def normal(self) -> NormalBehaviourDetector | None:
        """The learnt variant's detector (None without the learnt variant)."""
        return self.layer.detector if self.layer is not None else None

    def attach_blocks(self, consumer: BlockConsumer, variant: str, period_s: float) -> None:
        """Feed the block means of ``variant``'s residuals to ``consumer`` (the learnt
        variant's detector, or learning: service/commissioning/normal.py)."""
        blocks = blocks_for(self.cfg, self.m, period_s, consumer)
        detector = consumer if isinstance(consumer, NormalBehaviourDetector) else None
        self.layer = BlockFeed(blocks, self.variants.index(variant), detector)

    def _feed_blocks(self, t_s: float, u: float, p1: float, p2: float, v: float) -> None:
        """One sample into the blocks: none while the decisions are quiet or after a late
        sample (what the loop does then is not its normal behaviour)."""
        layer = self.layer
        assert layer is not None
        if t_s < self._late_until_s or self._settling(t_s):
            layer.blocks.restart()
            return
        i, res = layer.row, arsr.RES
        p, vs = self.rec.pstate, self.rec.vstate
        layer.blocks.add(t_s, u, p1, p2, v, float(p[i, 0, res]), float(p[i, 1, res]),
                         float(vs[i, res]))
        n = layer.detector
        if n is not None and n.alarm:
            n.alarm = False
            self.decision["learnt"].detect(t_s, _RESIDUAL)

    def _residuals(self, fdi: FdiConfig, model: ModelConfig,
                   period_s: float) -> arsr.Reconstructions:
        """The reconstructions of all variants (P1, P2 and the velocity) and their constants."""
        r = fdi.residuals
        pgains = arsr.gains(r.arsr_gain_per_s, period_s, r.pressure_noise_band_pa,
                            r.persistence_samples)
        vgains = arsr.gains(r.velocity_arsr_gain_per_s, period_s, r.velocity_noise_band_m_per_s,
                            r.persistence_samples)
        coef = np.array([self._variant_coefficients(v) for v in self.variants])
        return arsr.Reconstructions(len(self.variants), pgains, vgains,
                                    residual_model_constants(fdi, model), coef)

    @property
    def pstate(self) -> np.ndarray:
        """The pressure reconstructions: (variants, 2, fields)."""
        return self.rec.pstate

    @property
    def vstate(self) -> np.ndarray:
        """The velocity reconstructions: (variants, fields)."""
        return self.rec.vstate

    @property
    def beta_n(self) -> float:
        return self.m.bulk_modulus_pa.nominal

    @property
    def kq_n(self) -> float:
        return self.m.flow_gain_m3_per_s_sqrt_pa.nominal

    def set_supply(self, supply: SupplyInForce) -> None:
        """The supply pressure the models use and the interval the thresholds bound
        (service/supply.py); the component test widens the flow sets when it is not
        measured (docs/fdi.md, "Supply pressure")."""
        self.builder.set_supply(*supply[:4])
        self.sensors.bank.set_supply(supply[0])
        self.bls.set_supply_error(supply.offset_pa, supply.droop_pa_per_m3_per_s)
        mc = self.rec.model_consts
        mc[arsr.M_PS], mc[arsr.M_PS_LO], mc[arsr.M_PS_HI], mc[arsr.M_DROOP] = supply[:4]
        self.supply_measured = supply.measured
        self.components.supply_measured = supply.measured

    @property
    def est(self) -> Estimates:
        """The current physical estimates."""
        return self.ident.est

    @property
    def drift_mean(self) -> float | None:
        """The observer bank's drift deviation [m/s] (None before it was armed)."""
        return self.sensors.drift_rate()

    @property
    def last_jump(self) -> PressureStep | None:
        """The last confirmed one-channel pressure step of the reported variant."""
        return self.steps.last

    def forget_last_jump(self) -> None:
        """The step has been used (a correction withdrawn on it)."""
        self.steps.last = None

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
        k = self.cfg.bls.k_sigma
        wb = min(wb_full, max((k * e.bulk_modulus_sd + e.bulk_modulus_bias) / self.beta_n, 0.03))
        wq = min(wq_full, max(k * e.flow_gain_sd + e.flow_gain_bias, 0.03))
        wlk = [min(w, max(k * e.leak_sd[h] + e.leak_bias[h], 0.1 * w))
               for w, h in zip(wl, HYPOTHESES, strict=True)]
        return wb, wq, wlk[0], wlk[1], wlk[2]

    def _variant_coefficients(self, variant: str) -> tuple[float, ...]:
        """(beta, k_q, C_tm, C_em1, C_em2, w_beta, w_q, w_ctm, w_cem1, w_cem2) for a variant:
        recomputed when a batch-LS window is accepted, constant in between."""
        m, e = self.m, self.est
        if variant in _ADAPTIVE and e.accepted_windows:
            # the estimates projected into the healthy sets (the seed's projection): a fault
            # outside them cannot be absorbed into the model the residuals compare with
            b, q = m.bulk_modulus_pa, m.flow_gain_m3_per_s_sqrt_pa
            beta = min(max(e.bulk_modulus_pa, b.min), b.max)
            kq = self.kq_n * min(max(e.flow_gain_factor, q.min / q.nominal), q.max / q.nominal)
            known = self.known
            if known in CONTAMINATIONS:
                beta = max(e.bulk_modulus_pa, 0.05 * b.min)  # the isolated fault's estimate
            elif known in FLOW_GAIN_FAULTS:
                kq = self.kq_n * min(max(e.flow_gain_factor, 0.05), q.max / q.nominal)
            leak_max = math.inf if known in LEAK_FAULTS else 1.0
            ctm = cem1 = cem2 = 0.0
            if e.best_leak == "I":
                ctm = min(max(e.leak["I"], 0.0), leak_max * m.internal_leakage_m3_per_s_pa.max)
            elif e.best_leak == "E1":
                cem1 = min(max(e.leak["E1"], 0.0),
                           leak_max * m.external_leakage_1_m3_per_s_pa.max)
            elif e.best_leak == "E2":
                cem2 = min(max(e.leak["E2"], 0.0),
                           leak_max * m.external_leakage_2_m3_per_s_pa.max)
        else:
            beta, kq = self.beta_n, self.kq_n
            ctm, cem1, cem2 = m.internal_leakage_m3_per_s_pa.nominal, 0.0, 0.0
        return (beta, kq, ctm, cem1, cem2, *self._widths(variant))

    def _on_window(self, w: WindowResult) -> None:
        suspected = self.sensors.suspected or self.sensors.best is not None or self.alarmed
        self.ident.on_window(w, suspected)
        self.rec.coef[:] = [self._variant_coefficients(v) for v in self.variants]
        self.components.bank_leak = self.sensors.best_leak()
        self.components.on_window(w.t_s, self.ident, self.decision.values())

    # --- per sample ------------------------------------------------------------------
    def step(self, t_s: float, x: float, p1: float, p2: float, v: float, u_applied: float,
             periods: int = 1) -> None:
        """One sample; ``u_applied`` is the valve command in force from now on (0 when the
        node holds the spool at centre), ``periods`` the sample times since the last
        sample (> 1 after lost frames: the reconstructions restart here)."""
        if self._quiet_after_gap:
            self._quiet_after_gap = False
            for d in self.decision.values():
                d.quiet_until_s = max(d.quiet_until_s, t_s + self.cfg.decision.restart_quiet_s)
        b, bls, sp = self.builder, self.bls, self.spool
        slot = bls.slot()
        xv = kernels.front(x, p1, p2, v, u_applied, periods, sp.state, sp.k, b.consts, b.h1,
                           b.h2, b.started, b.matrix, b.stack, bls.buf, slot)
        if periods > 1:  # the reconstructions cannot be propagated over the gap
            self.reset_residuals()
        w = bls.advance(t_s)
        if w is not None:
            self._log_window(t_s, w)
            self.window = w
            self._on_window(w)
        moving = abs(v) > 5e-3
        slow = self.ident.slow
        # the bank compares velocities from the flow equations: without a measured supply
        # their error is as large as the faults it looks for (docs/fdi.md, "Supply
        # pressure"), so it is off then
        bank_on = (self.est.accepted_windows > 0 and slow is not None and self.supply_measured
                   and t_s >= self._late_until_s and self.sensors.take())
        st, rec = self.stuck, self.rec
        flags, stuck = kernels.back(
            x, p1, p2, v, xv, rec.model_consts, rec.coef, rec.pstate, rec.vstate,
            rec.pgains, rec.vgains, self.cfg.jump.jump_threshold_pa, st.last, st.count,
            st.samples, moving)
        if bank_on:
            assert slow is not None
            bank = self.sensors.bank
            bank_step(bls.buf[slot], p1, p2, xv, slow[0], slow[1], slow[2], bank.consts,
                      bank.gram, bank.filt, bank.out, bank.rows, bank.scratch, bank.cols)
        null = self.null_shift.update(x, p1, p2, u_applied)
        if null is not None:
            for d in self.decision.values():
                d.detect(t_s, Detector.NULL, _NULL_SHIFT)
                d.isolate(t_s, _NULL_SHIFT, null)
        self._decide(t_s, x, p1, p2, flags, stuck, bank_on)
        if self.layer is not None:
            self._feed_blocks(t_s, u_applied, p1, p2, v)

    def _log_window(self, t_s: float, w: WindowResult) -> None:
        for name, reason in w.decisions.items():
            if self._last_decisions.get(name, "")[:6] != reason[:6]:  # updated <-> held
                log.info("batch LS %s at t=%.3f s: %s", name, t_s, reason)
        self._last_decisions = w.decisions

    def _decide(self, t_s: float, x: float, p1: float, p2: float, flags: int, stuck: int,
                bank_on: bool) -> None:
        """What this sample's residuals and checks tell the decisions."""
        decisions = self.decision
        if flags & arsr.ALARMS:
            for i, variant in enumerate(self.variants):
                # the learnt variant's residual alarms come from its CUSUMs (_feed_blocks)
                if (flags >> (2 * i)) & 3 and variant != "learnt":
                    decisions[variant].detect(t_s, _RESIDUAL)
        if self.steps.any_pending or flags & arsr.JUMP_FLAG:
            self.steps.check(t_s, self.pstate, list(decisions.values()))
        if stuck >= 0:
            for d in decisions.values():
                d.detect(t_s, _STUCK, STUCK[stuck])
                d.isolate(t_s, STUCK[stuck], (x, p1, p2)[stuck])
        if bank_on:
            # a leakage only suspected (two one-path fits above their own sets: healthy
            # leakages can keep it so for good) stops only the drift hypothesis; the bank's
            # own leakage hypotheses compete with the bias ones (docs/fdi.md, "The observer
            # bank"). Nothing is learnt while the decisions are quiet (the start, a restart,
            # an outage): the loop and the estimators settle, and that is no healthy baseline
            comp = self.components
            self.sensors.decide(t_s, comp.candidate, self.alarmed or self._settling(t_s),
                                decisions.values(), comp.leak_suspected)
        for d in decisions.values():
            d.tick(t_s)
        if self.known is None:
            self._watch(t_s)

    def _watch(self, t_s: float) -> None:
        """Once the reported decision has isolated a fault, that fault goes into the model
        the residuals compare with (its estimate no longer projected into the healthy set)
        and the decision watches for a fault of another class (docs/fdi.md, "After the
        first fault"), from ``restart_quiet_s`` on: the loop and the reconstructions settle
        on the new model first."""
        d = self.decision[self.cfg.variant]
        iso = d.status.isolated
        if iso not in MODEL_FAULTS:
            return  # a sensor fault is in the model once corrected (the accommodation says)
        self.watch_second(t_s)

    def watch_second(self, t_s: float) -> None:
        """The reported decision's isolated fault is in the model now (its estimate in the
        reconstructions, or its reading corrected): watch for a fault of another class."""
        d = self.decision[self.cfg.variant]
        iso = d.status.isolated
        if iso is IsolatedFault.NONE or iso is IsolatedFault.UNKNOWN or self.known is not None:
            return
        d.watch(t_s, self.cfg.decision.restart_quiet_s)
        self._hold_in_model(iso)

    def _hold_in_model(self, fault: IsolatedFault | None) -> None:
        """The isolated fault the models hold (None: the healthy model), and what follows
        from it for the leakage candidates, the leakage scaling and the reconstructions."""
        self.known = fault
        self.components.known_leak = fault in LEAK_FAULTS
        self.components.known = fault
        self.ident.beta_known = fault in CONTAMINATIONS
        self.rec.coef[:] = [self._variant_coefficients(v) for v in self.variants]

    def _fresh_decisions(self, t_s: float) -> None:
        """Fresh decisions, quiet for ``restart_quiet_s``, on the healthy model; fresh
        component streaks, drift windows (same baseline) and reconstructions."""
        quiet = t_s + self.cfg.decision.restart_quiet_s
        self.decision = {v: Decision(self.cfg.decision.isolation_timeout_s, quiet) for v in self.variants}
        self._hold_in_model(None)
        self.restart_drift_windows()
        self.components.restart()
        self.reset_residuals()

    def channels(self, variant: str) -> tuple[float, float, bool, float, float, bool,
                                                float, float, bool]:
        """(residual, threshold, alarm) of P1, P2 and the velocity of one variant."""
        i = self.variants.index(variant)
        c1, c2, cv = self.pstate[i, 0], self.pstate[i, 1], self.vstate[i]
        res, thr, alarm = arsr.RES, arsr.THR, arsr.ALARM
        return (float(c1[res]), float(c1[thr]), bool(c1[alarm]), float(c2[res]),
                float(c2[thr]), bool(c2[alarm]), float(cv[res]), float(cv[thr]),
                bool(cv[alarm]))

    def _settling(self, t_s: float) -> bool:
        """Some variant's decision is still quiet (after the start, a restart, an outage)."""
        for d in self.decision.values():  # noqa: SIM110 (per sample, as `alarmed`)
            if t_s < d.quiet_until_s:
                return True
        return False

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
        return self.steps.pending

    def drift_rate(self) -> float | None:
        """Rate [m/s] of a drifting position reading (the observer bank's drift deviation);
        None while the bank is not armed."""
        return None if self.known in MODEL_FAULTS else self.sensors.drift_rate()

    def drift_estimate(self, t_s: float) -> tuple[float, float] | None:
        """(rate [m/s], offset built up [m]) at ``t_s`` of a drifting position reading; None
        while the bank is not armed."""
        return None if self.known in MODEL_FAULTS else self.sensors.drift_estimate(t_s)

    def bias_deviation(self, channel: int) -> float | None:
        """What the bank still sees of a P1 (0) or P2 (1) bias [Pa]; None while not armed,
        and while a component fault is in the model (the bank's flows do not hold it)."""
        return None if self.known in MODEL_FAULTS else self.sensors.bias(channel)

    def restart_drift_windows(self) -> None:
        """After a sensor reading was corrected: a fresh bank window, same baselines."""
        self.sensors.restart()

    def fault_cleared(self) -> bool:
        """The isolated component fault is no longer supported by the batch-LS estimates
        (no component candidate for ``clear_windows`` consecutive windows)."""
        return self.components.fault_cleared()

    def restart(self, t_s: float) -> None:
        """After a fault was cleared: a fresh decision (single-fault hypothesis anew), quiet
        for ``restart_quiet_s`` while the loop settles, and fresh reconstructions."""
        # the slow averages (and the drift baselines built on them) were held while the
        # fault was suspected: they are kept
        self._fresh_decisions(t_s)
        self.ident.restart()
        self.null_shift.restart()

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
        self.null_shift.restart()
        self.builder.started[0] = 0.0
        self.spool.state[:] = 0.0  # the node held the spool at centre
        self.bls.restart()

    def reset_residuals(self) -> None:
        """Restart the state reconstructions (after a sensor reading was corrected)."""
        self.rec.reset()
        if self.layer is not None:
            self.layer.blocks.restart()

    def late_sample(self, t_s: float) -> None:
        """The sample of ``t_s`` came late (service/node.py): the command the models take as
        in force reached the node a period later. That is timing, not the plant: the
        reconstructions restart, and for ``late_quiet_s`` no new alarm is raised and the
        drift windows take no sample (docs/bus_faults.md, "Late samples")."""
        self._late_until_s = t_s + self.cfg.decision.late_quiet_s
        for d in self.decision.values():
            d.quiet_until_s = max(d.quiet_until_s, self._late_until_s)
        self.reset_residuals()

    def after_oscillation(self, t_s: float) -> None:
        """The loop oscillated (service/oscillation.py): what the detectors saw while it
        built up is not a plant fault. A detection not yet acted on is withdrawn, and no
        new one is raised for ``restart_quiet_s`` while the detuned loop settles; the
        reconstructions restart. (An isolation already compensated is the accommodation's
        to judge.)"""
        self._fresh_decisions(t_s)
        self.steps.last = None

    def unexplained(self, t_s: float) -> None:
        """The accommodation check found that the fault hypothesis does not explain the
        data: the reported decision says UNKNOWN from now on."""
        self.decision[self.cfg.variant].unexplained(t_s)

    def status(self, variant: str = "adaptive") -> FdiStatus:
        return self.decision[variant].status

