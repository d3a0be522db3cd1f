"""The active tests' state machine (docs/fdi.md, "Active standstill tests"): a detection
asks for the test its signature names; where the machine permits it (and, ``at_dwell``,
once the reference rests), the trajectory slows to rest along its own path (STOP: the
pipeline ramps its rate to 0), the position loop holds the axis where it stopped, the
test's open-loop phases run, the verdict is given, and the loop holds again before the
trajectory's rate ramps back up from where it stopped.

Pure: the samples, the permission and the time come in; the commands, the state and the
reports go out. Guards (each abandons the test, ABORTED): the permission withdrawn, a lost
frame (a sample more than one period after the last), the valve node not applying the
commands, a reading that is not finite, the reading farther than ``max_motion_m`` from
where the open-loop phases began, the test running past its phases' length.
"""

import logging
import math
from dataclasses import dataclass
from enum import Enum

from dbc.catalogue import CATALOGUE
from dbc.messages import IsolatedFault, StandstillTest, TestState
from service.active_tests import (
    flow_step,
    null_hold,
    pressure_consistency,
    pressure_step,
    standstill_velocity,
)
from service.active_tests.continuity import HYPOTHESES, ContinuityWindows, Fit
from service.active_tests.flows import SpoolModel, ValveFlows
from service.active_tests.programs import (
    Phase,
    StandstillTestProgram,
    TestContext,
    Verdict,
    judge,
)
from service.active_tests.report import TestReport
from service.config import ServiceConfig
from service.fdi.decision import FdiStatus

log = logging.getLogger(__name__)

#: each catalogued test's program
PROGRAMS: dict[StandstillTest, StandstillTestProgram] = {
    StandstillTest.NULL_HOLD: null_hold.TEST,
    StandstillTest.FLOW_STEP: flow_step.TEST,
    StandstillTest.PRESSURE_STEP: pressure_step.TEST,
    StandstillTest.STANDSTILL_VELOCITY: standstill_velocity.TEST,
    StandstillTest.PRESSURE_CONSISTENCY: pressure_consistency.TEST,
}


class Battery:
    """For a fault nothing isolated (UNKNOWN): the null hold, the flow step and the
    pressure step in a row, every hypothesis a candidate."""

    kind = StandstillTest.NULL_HOLD
    candidates = HYPOTHESES

    def phases(self, ctx: TestContext) -> tuple[Phase, ...]:
        # the steps first: out and back, they end near where they began; the null hold
        # last, it lets the rod creep
        return (pressure_step.TEST.phases(ctx) + flow_step.TEST.phases(ctx)
                + null_hold.TEST.phases(ctx))

    def decide(self, fit: Fit | None, suspected: IsolatedFault, ctx: TestContext) -> Verdict:
        return judge(fit, self.candidates, suspected, ctx)[0]


BATTERY = Battery()
#: the test may run this much longer than its phases before it is abandoned [s]
TIMEOUT_MARGIN_S = 0.5


class Stage(Enum):
    IDLE = "idle"
    WAITING = "waiting"
    STOP = "stop"
    SETTLE = "settle"
    RUN = "run"
    RESUME = "resume"


def program_for(fault: IsolatedFault) -> StandstillTestProgram | None:
    """The test a suspected fault's signature names (the catalogue's), the battery for an
    unknown one; None: no test (its detector's evidence stands alone)."""
    if fault is IsolatedFault.UNKNOWN:
        return BATTERY
    kind = CATALOGUE[fault].test
    return PROGRAMS.get(kind)


class ActiveTests:
    """One pipeline's active tests."""

    def __init__(self, cfg: ServiceConfig) -> None:
        self.cfg = cfg
        #: never where nothing could hold the axis (no monitor, no ARC)
        self.mode = (cfg.fdi.active_tests if cfg.fdi.enabled and cfg.controller == "arc"
                     else "never")
        self.tests = cfg.fdi.tests
        self.period_s = cfg.runtime.period_s
        r = cfg.fdi.regressors
        self.stage = Stage.IDLE
        #: what FAULT_STATUS reports
        self.state = TestState.NONE
        #: the test running or last run
        self.kind = StandstillTest.NONE
        #: every finished test, oldest first
        self.reports: list[TestReport] = []
        #: the position the loop holds while a test is due or runs (None: the trajectory)
        self.hold_position_m: float | None = None
        #: the verdict of the test that just ended (taken by the pipeline)
        self.verdict: Verdict | None = None
        self._spool = SpoolModel(r.valve_omega_rad_per_s, r.valve_damping, self.period_s)
        #: the machine permits active tests now (its permission frame)
        self.permitted = False
        #: the event of the verdict just given (taken by the pipeline)
        self.event: tuple[str, float] | None = None
        self._tested: set[tuple[float | None, IsolatedFault]] = set()
        self._suspected = IsolatedFault.NONE
        self._stage_started_s = 0.0
        self._requested_s = 0.0
        self._rest_since_s: float | None = None
        self._run: _Run | None = None

    @property
    def busy(self) -> bool:
        """The test has the axis (stopping, settling, running or resuming)."""
        return self.stage in (Stage.STOP, Stage.SETTLE, Stage.RUN, Stage.RESUME)

    # --- requests -------------------------------------------------------------------------
    def want(self, t_s: float, fault: FdiStatus) -> None:
        """The reported status of this sample: ask for the test it names (once per fault)."""
        if self.mode == "never" or self.stage is not Stage.IDLE or not fault.alarm:
            return
        iso = fault.isolated
        if iso is IsolatedFault.NONE or fault.confidence >= 1.0:
            return
        key = (fault.detection_time_s, iso)
        program = program_for(iso)
        if key in self._tested or program is None:
            return
        self._tested.add(key)
        self._suspected = iso
        self._requested_s = t_s
        self.stage, self.state = Stage.WAITING, TestState.WAITING
        self.kind = program.kind
        self._rest_since_s = None
        log.info("active test %s wanted at t=%.3f s for %s", self.kind.name, t_s, iso.name)

    def withdraw(self) -> None:
        """The fault is gone (or the axis stopped): a test not started yet is not run."""
        if self.stage is Stage.WAITING:
            self.stage, self.state = Stage.IDLE, TestState.NONE

    # --- per sample ------------------------------------------------------------------------
    def may_start(self, t_s: float, permitted: bool, node_active: bool,
                  reference_speed_m_per_s: float) -> bool:
        """A waiting test may start now."""
        if not (permitted and node_active):
            self._rest_since_s = None
            return False
        if self.mode == "on_detection":
            return True
        if abs(reference_speed_m_per_s) >= self.tests.dwell_speed_m_per_s:
            self._rest_since_s = None
            return False
        if self._rest_since_s is None:
            self._rest_since_s = t_s
        return t_s - self._rest_since_s >= self.tests.dwell_settle_s

    def begin(self, t_s: float, ctx: TestContext, null_command: float) -> None:
        """The test begins: the trajectory slows to rest (the pipeline ramps its rate)."""
        self.stage, self.state = Stage.STOP, TestState.RUNNING
        self._stage_started_s = t_s
        program = program_for(self._suspected)
        assert program is not None
        self._run = _Run(program, program.phases(ctx), ctx, null_command)
        log.info("active test %s started at t=%.3f s", self.kind.name, t_s)

    def stopped(self, t_s: float, reference_m: float) -> None:
        """The reference came to rest at ``reference_m``: hold it and settle there."""
        self.hold_position_m = reference_m
        self.stage = Stage.SETTLE
        self._stage_started_s = t_s

    def step(self, t_s: float, position_m: float, p1_pa: float, p2_pa: float, periods: int,
             node_active: bool, permitted: bool, last_command: float) -> float | None:
        """The open-loop command of this sample (None: the position loop holds)."""
        stage = self.stage
        if stage is Stage.RESUME:
            if t_s - self._stage_started_s >= self.tests.resume_s:
                self.stage, self.hold_position_m = Stage.IDLE, None
                self._run = None
            return None
        trouble = self._trouble(periods, node_active, permitted, position_m, p1_pa, p2_pa)
        if stage is Stage.STOP:
            if trouble is not None:
                self._end(t_s, self._aborted(trouble), None)
            return None
        if stage is Stage.SETTLE:
            if trouble is not None:
                self._end(t_s, self._aborted(trouble), self._fit())
                return None
            if t_s - self._stage_started_s < self.tests.hold_settle_s:
                return None
            self._start_run(t_s, position_m, last_command)
        run = self._run
        assert run is not None and run.windows is not None
        motion = abs(position_m - run.start_position_m)
        run.motion_m = max(run.motion_m, motion)
        if trouble is None and motion > self.tests.max_motion_m:
            trouble = f"moved {motion * 1e3:.3g} mm (limit {self.tests.max_motion_m * 1e3:g} mm)"
        if trouble is None and t_s - run.started_s > run.length_s() + TIMEOUT_MARGIN_S:
            trouble = "timeout"
        if trouble is not None:
            self._end(t_s, self._aborted(trouble), self._fit())
            return None
        spool = self._spool.advance(last_command)
        run.windows.add(position_m, p1_pa, p2_pa, spool, run.ctx.supply_pa)
        phase = run.phase(t_s)
        if phase is None or motion > self.tests.phase_motion_share * self.tests.max_motion_m:
            fit = self._fit()
            self._end(t_s, run.program.decide(fit, self._suspected, run.ctx), fit)
            return None
        return run.null_command + (phase.opening or 0.0)

    # --- internals -------------------------------------------------------------------------
    def _trouble(self, periods: int, node_active: bool, permitted: bool, x: float, p1: float,
                 p2: float) -> str | None:
        if not permitted:
            return "the machine withdrew its permission"
        if periods > 1:
            return f"a lost frame ({periods - 1} periods without a sample)"
        if not node_active:
            return "the valve node does not apply the commands"
        if not (math.isfinite(x) and math.isfinite(p1) and math.isfinite(p2)):
            return "a reading that is not finite"
        return None

    def _start_run(self, t_s: float, position_m: float, last_command: float) -> None:
        run = self._run
        assert run is not None
        t = run.ctx.tests
        flows = ValveFlows(run.ctx.model.flow_gain_m3_per_s_sqrt_pa.nominal,
                           t.null_map.conductances_m3_per_s_sqrt_pa, t.null_map.underlap_width,
                           run.ctx.model.return_pressure_pa)
        run.windows = ContinuityWindows(run.ctx.model, t, flows, self.period_s)
        self._spool.start(last_command)
        self.stage = Stage.RUN
        run.started_s = run.phase_started_s = t_s
        run.start_position_m = position_m

    def _fit(self) -> Fit | None:
        """The fit over the test's samples so far (None: the open-loop phases never ran)."""
        run = self._run
        if run is None or run.windows is None:
            return None
        return run.windows.fit(run.program.candidates)

    def _aborted(self, why: str) -> Verdict:
        return Verdict(TestState.ABORTED, IsolatedFault.NONE, 0.0, 0.0, why)

    def _end(self, t_s: float, verdict: Verdict, fit: Fit | None) -> None:
        self.verdict = verdict
        self.state = verdict.outcome
        self.event = (f"{self.kind.name} {verdict.outcome.name} {verdict.fault.name}",
                      verdict.confidence)
        run = self._run
        estimates: dict[str, float] = {}
        if fit is not None:
            estimates = {f"{h}_size": s for h, s in fit.sizes.items()}
            estimates.update({f"{h}_drop": fit.drop(h) for h in fit.sizes})
            estimates["windows"] = float(fit.windows)
        started = run.started_s if run is not None and math.isfinite(run.started_s) else t_s
        self.reports.append(TestReport(
            self.kind, verdict.outcome, self._requested_s, started, t_s, self._suspected,
            verdict.fault, verdict.size, verdict.confidence,
            run.motion_m if run is not None else 0.0, verdict.reason, estimates))
        log.warning("active test %s at t=%.3f s: %s, %s (%s)", self.kind.name, t_s,
                    verdict.outcome.name, verdict.fault.name, verdict.reason)
        self.stage = Stage.RESUME
        self._stage_started_s = t_s


@dataclass(slots=True)
class _Run:
    """The test under way: its program and phases, what it knows, its samples so far."""

    program: StandstillTestProgram
    phases: tuple[Phase, ...]
    ctx: TestContext
    null_command: float
    windows: ContinuityWindows | None = None
    phase_index: int = 0
    phase_started_s: float = math.nan
    started_s: float = math.nan
    start_position_m: float = 0.0
    motion_m: float = 0.0

    def length_s(self) -> float:
        return sum(p.duration_s for p in self.phases)

    def phase(self, t_s: float) -> Phase | None:
        """The phase of ``t_s`` (None: all done); a new phase tells the windows."""
        while self.phase_index < len(self.phases):
            p = self.phases[self.phase_index]
            if t_s - self.phase_started_s < p.duration_s - 1e-9:
                return p
            self.phase_index += 1
            self.phase_started_s = t_s
            if self.windows is not None and self.phase_index < len(self.phases):
                self.windows.new_phase(bool(self.phases[self.phase_index].opening))
        return None
