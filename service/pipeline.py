"""The service's pure per-sample pipeline: measurement in, valve command (and internals) out.

The runtime (``service/runtime.py``) calls :meth:`Pipeline.step` once per valid sensor
frame with the sample time it derived from the frame counters; replay and evaluation call
the same object without a bus. No clock, bus or file in here.
"""

import logging
from typing import NamedTuple

import numpy as np
from mypy_extensions import mypyc_attr

from dbc.messages import (
    AccommodationState,
    DetectedClass,
    IsolatedFault,
    StandstillTest,
    TestState,
)
from service.accommodation import Accommodation
from service.active_tests.programs import TestContext, Verdict, with_known
from service.active_tests.report import TestReport
from service.active_tests.runner import ActiveTests, Stage
from service.arc import ArcController
from service.commissioning.script import ScriptRunner, commissioning_scripts
from service.config import ServiceConfig
from service.device import Measurement
from service.events import EventKind, FaultEvents, ServiceEvent
from service.fdi.decision import FdiStatus
from service.fdi.monitor import FaultMonitor
from service.fdi.spool import SpoolWatch
from service.model import ScaledModel
from service.oscillation import EstimateSnapshots, OscillationWatch
from service.pid import PidController
from service.supply import SupplyInForce, SupplyReadings, SupplySet
from service.trajectory import Trajectory, TrajectoryPoint
from service.velocity import VelocityObserver

log = logging.getLogger(__name__)

_OFF, _ACTIVE, _SAFE_STOP = AccommodationState.OFF, AccommodationState.ACTIVE, AccommodationState.SAFE_STOP
_HOMING = AccommodationState.HOMING_REQUIRED
#: the confidence reported for an isolation a test did not confirm
NOT_CONFIRMED_CONFIDENCE = 0.25


class StepResult(NamedTuple):
    """What one pipeline step produced. ``command`` is the valve command in [-1, 1];
    ``fault`` the reported variant's status, ``accommodation`` the compensation state and
    ``events`` the fault events of this sample (service/events.py): everything downstream
    (the bus frames, the log, the summaries) reads the decisions from here."""

    command: float
    reference_m: float
    velocity_estimate_m_per_s: float
    z1_m: float = 0.0
    z2_m_per_s: float = 0.0
    z3: float = 0.0
    saturated: bool = False
    fault: FdiStatus | None = None
    accommodation: AccommodationState = AccommodationState.OFF
    events: tuple[ServiceEvent, ...] = ()
    test_state: TestState = TestState.NONE


#: an active test's reference slows to rest along its path, and speeds up again after the
#: test, with its rate ramped over this long [s]: it adds at most 1.5 |v| / STOP_RAMP_S of
#: deceleration and covers STOP_RAMP_S / 2 of the path's time (docs/fdi.md, "Pausing the
#: reference")
STOP_RAMP_S = 0.3


@mypyc_attr(allow_interpreted_subclasses=True)  # (tests script its decisions by subclassing)
class Pipeline:
    """Estimator + controller of the service, stepped once per sensor sample."""

    def __init__(self, cfg: ServiceConfig) -> None:
        self.cfg = cfg
        period = cfg.runtime.period_s
        self.model = ScaledModel(cfg.model, cfg.arc.pressure_scale_pa)
        self.trajectory = Trajectory(cfg.trajectory)
        self.observer = VelocityObserver(cfg.arc.velocity_observer_rad_per_s, period)
        self.arc = ArcController(self.model, cfg.arc, period) if cfg.controller == "arc" else None
        self.pid = PidController(cfg.pid, period) if cfg.controller == "pid" else None
        self.monitor = FaultMonitor(cfg.fdi, cfg.model, period) if cfg.fdi.enabled else None
        self.accommodation = Accommodation(cfg, self.model, self.trajectory, self.arc,
                                           self.monitor)
        self.samples = 0
        #: the active standstill tests (never run with ``fdi.active_tests: never``)
        self.active_tests = ActiveTests(cfg)
        self._last_command = 0.0
        self.last_measurement: Measurement | None = None
        self.last_reference: TrajectoryPoint | None = None
        self._events = FaultEvents()
        self.oscillation = OscillationWatch(cfg.oscillation, period)
        self.spool_watch = SpoolWatch(cfg.realism, period) if cfg.fdi.enabled else None
        self._oscillation_event: ServiceEvent | None = None
        nominal = self.theta_hat.copy()
        self._theta_snapshots = EstimateSnapshots(nominal)
        self._supply = SupplyReadings(SupplySet.of(cfg), cfg.runtime.supply_timeout_s)
        self._apply_supply(self._supply.in_force)
        #: open-loop scripts run in place of the controller (the standstill tests of
        #: commissioning, then the return home)
        self.scripts = ScriptRunner(*commissioning_scripts(cfg))

    def set_supply_pressure(self, t_s: float, supply_pa: float) -> None:
        """A reading of the supply pressure (SUPPLY_DATA) at service time ``t_s``: the models
        use it until a newer one, or until none came for ``runtime.supply_timeout_s``
        (service/supply.py). A reading the supply set does not allow is not used."""
        supply = self._supply.reading(t_s, supply_pa)
        if supply is not None:
            self._apply_supply(supply)

    @property
    def test_permitted(self) -> bool:
        """The machine permits active tests (its permission frame; the in-process loop
        grants it as the simulated node does by default)."""
        return self.active_tests.permitted

    @test_permitted.setter
    def test_permitted(self, permitted: bool) -> None:
        self.active_tests.permitted = permitted

    @property
    def test_reports(self) -> list[TestReport]:
        """Every finished test, oldest first (the recorder logs each once)."""
        return self.active_tests.reports

    @property
    def test_kind(self) -> StandstillTest:
        """The test running or last run (FAULT_ESTIMATE.TestKind)."""
        return self.active_tests.kind

    @property
    def supply(self) -> SupplySet:
        """The supply's set from the config."""
        return self._supply.set

    @property
    def supply_in_force(self) -> SupplyInForce:
        """What the models use now (measured or the set bounded)."""
        return self._supply.in_force

    def _apply_supply(self, supply: SupplyInForce) -> None:
        self._supply.in_force = supply
        self.model.set_supply_pressure(supply.pressure_pa)
        if self.arc is not None:
            self.arc.set_supply_pressure(supply.pressure_pa)
        if self.monitor is not None:
            self.monitor.set_supply(supply)

    @property
    def theta_hat(self) -> np.ndarray:
        return self.arc.theta_hat if self.arc is not None else self.model.theta.nominal

    @property
    def accommodating(self) -> IsolatedFault | None:
        """The isolated fault being compensated (None: none)."""
        return self.accommodation.active

    @property
    def accommodation_started_s(self) -> float | None:
        return self.accommodation.started_s

    @property
    def safe_stop_position_m(self) -> float | None:
        """The held position after a safe stop (None: following the trajectory)."""
        return self.accommodation.safe_stop_position_m

    def reference(self, t_s: float) -> TrajectoryPoint:
        """The reference the service follows at ``t_s``: the trajectory (paused while an
        active test held the axis), the position held during a test or after a safe stop
        (what a tracking error is measured against)."""
        return self._reference(t_s)

    def _reference(self, t_s: float) -> TrajectoryPoint:
        """The trajectory, or after a safe stop the position held at rest."""
        held = self.accommodation.safe_stop_position_m
        if held is not None:
            return TrajectoryPoint(held, 0.0, 0.0, 0.0)
        hold = self.active_tests.hold_position_m
        if hold is not None:
            return TrajectoryPoint(hold, 0.0, 0.0, 0.0)
        return self.trajectory.sample(t_s)

    def late_sample(self, t_s: float) -> None:
        """The sample about to be stepped at ``t_s`` came late: its command will act a period
        later than the models assume (the detectors are told; service/fdi/monitor.py)."""
        if self.monitor is not None:
            self.monitor.late_sample(t_s)

    def reset(self) -> None:
        """After a communication outage: restart the estimators (parameters are kept)."""
        self.observer.initialised = False
        self._last_command = 0.0
        if self.monitor is not None:  # the windows straddle the gap: start afresh
            self.monitor.restart_after_gap()
        if self.pid is not None:
            self.pid.reset()
        if self.spool_watch is not None:
            self.spool_watch.reset()

    def step(self, t_s: float, m: Measurement, periods: int = 1,
             node_active: bool = True, spool: float | None = None) -> StepResult:
        """One sample at service time t_s; ``periods`` sample times since the last one.

        ``node_active``: the valve node reports that it applies our commands (CiA 408
        ACTIVE). When it does not (HOLD, a fault reaction with the spool at centre), the
        models are driven with the command it does apply (0) and the ARC does not adapt:
        its estimates must not learn an open loop. ``spool``: the valve's spool position
        [-1, 1] when the profile reports it (the spool-follow check, service/fdi/spool.py)."""
        self.samples += 1
        supply = self._supply
        if supply.read_s is not None and t_s - supply.read_s > supply.timeout_s + 1e-9:
            self._apply_supply(supply.timed_out())
        if not node_active:
            self._last_command = 0.0
        m = self.accommodation.corrected(t_s, m)
        ref = self._reference(t_s)
        self.last_measurement, self.last_reference = m, ref  # what the recorder logs
        pl = self.model.load_pressure(m.p1_pa, m.p2_pa)
        accel = self.model.acceleration(self.theta_hat, pl, self.observer.velocity_m_per_s)
        v = self.observer.update(m.position_m, accel, periods)
        fault = None
        scripted = self.scripts.due(t_s)
        tests = self.active_tests
        testing = tests.busy
        if self.monitor is not None and not scripted and not testing:
            # the command computed at the previous sample is the one acting from now on
            self.monitor.step(t_s, m.position_m, m.p1_pa, m.p2_pa, v, self._last_command,
                              periods)
            fault = self.monitor.status(self.cfg.fdi.variant)
            if spool is not None:
                fault = self._spool_check(t_s, spool, periods, node_active, fault)
            self.accommodation.step(t_s, fault, m.position_m - ref.position_m)
            if tests.mode != "never":
                self._ask_for_test(tests, t_s, fault, ref, node_active)
                ref = self._reference(t_s)  # (a test or a safe stop may have begun)
                testing = tests.busy
        if testing:
            assert self.monitor is not None
            result = self._test_step(tests, t_s, m, v, periods, node_active, spool)
            if result is not None:
                return result
            fault = self.monitor.status(self.cfg.fdi.variant)
        if scripted:
            result = self._script_step(t_s, m, v, fault, spool)
            if result is not None:
                return result
        if self.arc is not None:
            return self._arc_step(self.arc, t_s, m, v, accel, ref, periods, node_active, spool,
                                  fault)
        return self._pid_step(m, v, ref, periods, spool, fault)

    def _script_step(self, t_s: float, m: Measurement, v: float, fault: FdiStatus | None,
                     spool: float | None) -> StepResult | None:
        """The running script's command (None: the last script has finished). The monitor
        is not stepped meanwhile: the tests take the axis where its model does not hold
        (against an end stop, the valve at its null) on purpose, and the standstill tests
        have their own guards."""
        u = self.scripts.step(t_s, m.position_m, m.p1_pa, m.p2_pa)
        if u is not None:
            self._last_command = u
            if spool is not None and self.spool_watch is not None:
                self.spool_watch.sent(u)
            return StepResult(u, m.position_m, v, 0.0, 0.0, 0.0, abs(u) >= 1.0, fault,
                              *self._decisions(fault))
        if self.monitor is not None:  # not stepped while the scripts ran (their tests
            self.monitor.restart_after_gap()  # leave the model: an end stop, a null valve)
        return None

    # --- the active tests ----------------------------------------------------------------
    def _ask_for_test(self, tests: ActiveTests, t_s: float, fault: FdiStatus,
                      ref: TrajectoryPoint, node_active: bool) -> None:
        """The status asks for a test; a waiting one begins once permitted (not while the
        axis is held by a safe stop: the hold is the reaction already)."""
        tests.want(t_s, fault)
        if tests.stage is not Stage.WAITING:
            return
        if self.accommodation.safe_stop_position_m is not None or not fault.alarm:
            tests.withdraw()
            return
        if tests.may_start(t_s, self.test_permitted, node_active, ref.velocity_m_per_s):
            assert self.monitor is not None
            earlier = tuple((f.isolated, f.size) for f in
                            self.monitor.decision[self.cfg.fdi.variant].earlier)
            ctx = TestContext(with_known(self.cfg.model, earlier), self.cfg.fdi.tests,
                              self.cfg.fdi, self._supply.in_force.pressure_pa,
                              tuple(f for f, _ in earlier))
            null = self.cfg.fdi.tests.null_map.command + self.accommodation.command_offset
            self.begin_test(t_s, ctx, null)

    def begin_test(self, t_s: float, ctx: TestContext, null_command: float) -> None:
        """The wanted test begins: the reference slows to rest along its path."""
        self.active_tests.begin(t_s, ctx, null_command)
        self.trajectory.ramp_rate(t_s, 0.0, STOP_RAMP_S)

    def _test_step(self, tests: ActiveTests, t_s: float, m: Measurement, v: float,
                   periods: int, node_active: bool, spool: float | None) -> StepResult | None:
        """A sample while a test holds the axis: its open-loop command (a result), or None
        when the position loop holds the paused reference (the caller steps the ARC)."""
        if tests.stage is Stage.STOP and self.trajectory.at_rest(t_s):
            tests.stopped(t_s, self.trajectory.sample(t_s).position_m)
        u = tests.step(t_s, m.position_m, m.p1_pa, m.p2_pa, periods, node_active,
                       self.test_permitted, self._last_command)
        if tests.verdict is not None:
            self._apply_verdict(t_s, tests.verdict)
            tests.verdict = None
            assert self.monitor is not None  # a confirmed fault is accommodated from now on,
            hold = tests.hold_position_m  # not after the hold that follows the test
            self.accommodation.step(t_s, self.monitor.status(self.cfg.fdi.variant),
                                    0.0 if hold is None else m.position_m - hold)
        if not tests.busy:  # resumed: the trajectory speeds up from where it stopped
            self.trajectory.ramp_rate(t_s, 1.0, STOP_RAMP_S)
            assert self.monitor is not None
            self.monitor.restart_after_gap()  # (its windows straddle the test)
        if u is None:
            return None
        self._last_command = u
        if spool is not None and self.spool_watch is not None:
            self.spool_watch.sent(u)
        assert self.monitor is not None
        fault = self.monitor.status(self.cfg.fdi.variant)
        return StepResult(u, m.position_m if tests.hold_position_m is None
                          else tests.hold_position_m, v, 0.0, 0.0, 0.0, abs(u) >= 1.0, fault,
                          *self._decisions(fault))

    def _apply_verdict(self, t_s: float, verdict: Verdict) -> None:
        """The test's verdict into every variant's decision (the test is one physical
        fact for all of them), and its event."""
        assert self.monitor is not None
        outcome = verdict.outcome
        for d in self.monitor.decision.values():
            if not d.status.alarm:
                continue
            if outcome is TestState.CONFIRMED:
                d.confirm(t_s)
            elif outcome is TestState.REISOLATED:
                d.reisolate(t_s, verdict.fault, verdict.size)
            elif (outcome in (TestState.INCONCLUSIVE, TestState.ABORTED)
                  and d.status.isolated is IsolatedFault.UNKNOWN):
                d.confirm(t_s)  # nothing explains it, not even the test: the axis is held
            else:
                d.not_confirmed(t_s, min(d.status.confidence, NOT_CONFIRMED_CONFIDENCE))

    def _arc_step(self, arc: ArcController, t_s: float, m: Measurement, v: float, accel: float,
                  ref: TrajectoryPoint, periods: int, node_active: bool, spool: float | None,
                  fault: FdiStatus | None) -> StepResult:
        """The ARC's command for the sample (of the predicted state with ``predict_delay``),
        the oscillation watch on it, the step's result."""
        x1, x2, p1, p2, ref_c = m.position_m, v, m.p1_pa, m.p2_pa, ref
        if self.cfg.arc.predict_delay:
            # the command acts one period later (transport delay): control the predicted
            # state at t + T (docs/controller.md, section D)
            t_ = self.cfg.arc.prediction_horizon_s
            comp = arc.compensation
            leak = 0.0
            if comp is not None and comp.kind in ("leakage", "withdraw-leakage"):
                # the compensated leakage belongs in the prediction too
                leak = comp.blend * comp.theta_f * self.model.beta_n * 1e-12
            x1, x2, p1, p2 = self.model.predict(arc.theta_hat, x1, x2, p1, p2,
                                                self._last_command, accel, t_, leak)
            ref_c = self._reference(t_s + t_)  # (held after a safe stop)
        out = arc.step(ref_c, x1, x2, p1, p2, periods, adapt=node_active)
        command = out.command
        self._last_command = command  # the model's command (about the model's null)
        acc = self.accommodation
        sent = command if acc.command_offset == 0.0 else acc.commanded(command)
        if spool is not None and self.spool_watch is not None:
            self.spool_watch.sent(sent)
        if self.cfg.oscillation.enabled:
            if self.oscillation.update(t_s, command, periods):
                self._on_oscillation(t_s)
            elif self._theta_snapshots.due(t_s) and self.oscillation.detected_s is None:
                # the estimates one and two seconds back, kept for the reaction above
                self._theta_snapshots.take(t_s, arc.estimates())
        return StepResult(sent, ref.position_m, v, out.z1, out.z2, out.z3, out.saturated,
                          fault, *self._decisions(fault))

    def _pid_step(self, m: Measurement, v: float, ref: TrajectoryPoint, periods: int,
                  spool: float | None, fault: FdiStatus | None) -> StepResult:
        """The PID's command for the sample, the step's result."""
        assert self.pid is not None
        u, sat = self.pid.command(ref.position_m - m.position_m, ref.velocity_m_per_s, periods)
        self._last_command = u
        u = self.accommodation.commanded(u)
        if spool is not None and self.spool_watch is not None:
            self.spool_watch.sent(u)
        return StepResult(u, ref.position_m, v, m.position_m - ref.position_m, 0.0, 0.0, sat, fault,
                          *self._decisions(fault))

    def _spool_check(self, t_s: float, spool: float, periods: int, node_active: bool,
                     fault: FdiStatus) -> FdiStatus:
        """The spool-follow check (service/fdi/spool.py). A spool that does not follow is
        a valve fault no compensation can carry: reported (VALVE_SPOOL_FAULT, its distance
        from the envelope as the size) and the axis held (safe stop). It stays reported."""
        watch = self.spool_watch
        assert watch is not None
        if watch.fault is None:
            if not node_active:
                watch.reset(spool)
            elif watch.update(t_s, spool, periods):
                log.warning("spool at %.4f does not follow its setpoint (%.3g outside the "
                            "envelope for %d samples) at t=%.3f s", spool, watch.residual,
                            watch.persistence, t_s)
                watch.fault = FdiStatus(True, DetectedClass.VALVE,
                                              IsolatedFault.VALVE_SPOOL_FAULT, watch.residual,
                                              t_s, t_s)
                self.accommodation.safe_stop(t_s, "the spool does not follow its setpoint")
        return watch.fault if watch.fault is not None else fault

    def _on_oscillation(self, t_s: float) -> None:
        """A sustained oscillation of the loop (service/oscillation.py): the gains reduced
        and the adaptation held, the detectors told that what they saw lately was the loop,
        not the plant (docs/controller.md, "Oscillation at run time")."""
        assert self.arc is not None
        factor = self.cfg.oscillation.gain_factor
        log.warning("oscillation of the loop at t=%.3f s (command above %g Hz: %.3g RMS): "
                    "gains x%g, adaptation held", t_s, self.cfg.oscillation.cutoff_hz,
                    self.oscillation.rms, factor)
        self.arc.detune(factor)
        # what the adaptation learnt while the oscillation built up is the oscillation: the
        # estimates go back to the snapshot at least a second old (nominal before)
        self.arc.restore_estimates(self._theta_snapshots.older.copy())
        if self.monitor is not None and self.accommodation.active is None:
            self.monitor.after_oscillation(t_s)
        self._oscillation_event = ServiceEvent(EventKind.OSCILLATION,
                                               f"gains x{factor:g}, adaptation held",
                                               self.oscillation.rms)

    def _decisions(self, fault: FdiStatus | None) -> tuple[AccommodationState,
                                                           tuple[ServiceEvent, ...], TestState]:
        """The accommodation state, the fault events and the test state of this sample."""
        if self.safe_stop_position_m is not None:
            state = _HOMING if self.accommodation.correction_capped else _SAFE_STOP
        else:
            state = _OFF if self.accommodating is None else _ACTIVE
        events = self._events.update(fault, self.accommodating, self.safe_stop_position_m)
        tests = self.active_tests
        if tests.event is not None:
            events = (ServiceEvent(EventKind.ACTIVE_TEST, *tests.event), *events)
            tests.event = None
        if self._oscillation_event is not None:
            events = (self._oscillation_event, *events)
            self._oscillation_event = None
        return state, events, tests.state
