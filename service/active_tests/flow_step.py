"""The flow step (docs/fdi.md, "Active standstill tests", "Flow step"): a small spool
opening out and the same back, beyond the widest underlap, for long enough that the flow
goes into steady motion: A1 dx = int k_q u sqrt(P_s - P1) dt to within the compression
term, so a lost flow gain shows directly against the identified one."""

from dataclasses import dataclass

from dbc.messages import IsolatedFault, StandstillTest, TestState
from service.active_tests.continuity import Fit
from service.active_tests.programs import Phase, TestContext, Verdict, judge, outside_set

#: air, water and a lost flow gain: the step confirms one of them, it does not re-isolate
#: among them (docs/fdi.md)
PAIR = (IsolatedFault.CONTAMINATION_AIR, IsolatedFault.CONTAMINATION_WATER,
        IsolatedFault.VALVE_GAIN_LOSS)
#: what the flow step tells apart
CANDIDATES = ("flow_gain", "compliance", "null_shift", "drift", "internal", "external_1",
              "external_2")


@dataclass(frozen=True, slots=True)
class FlowStep:
    kind: StandstillTest = StandstillTest.FLOW_STEP
    candidates: tuple[str, ...] = CANDIDATES

    def phases(self, ctx: TestContext) -> tuple[Phase, ...]:
        t = ctx.tests
        # twice the underlap width: the critical lands alone meter the flow
        opening = max(2.0 * t.null_map.underlap_width,
                      ctx.opening_for_speed(t.flow_step_travel_m / t.flow_step_s))
        duration = min(t.flow_step_s, t.flow_step_travel_m / max(
            1e-9, opening / ctx.opening_for_speed(1.0)))
        pause = t.between_steps_s
        return (Phase("null", pause, 0.0), Phase("step_out", duration, opening),
                Phase("null", pause, 0.0), Phase("step_back", duration, -opening),
                Phase("null", pause, 0.0))

    def decide(self, fit: Fit | None, suspected: IsolatedFault, ctx: TestContext) -> Verdict:
        verdict = judge(fit, self.candidates, suspected, ctx)[0]
        if (fit is not None and verdict.fault in PAIR and outside_set(
                "compliance", fit.joint_sizes[1], fit.joint_errors[1], ctx)):
            # the flow and the oil's compliance fitted together put the compliance outside
            # its set as well: a soft oil and a lost flow look alike here (docs/fdi.md)
            return Verdict(TestState.INCONCLUSIVE, IsolatedFault.NONE, 0.0, 0.0,
                           f"{verdict.reason}; but with the flow gain the compliance "
                           f"{fit.joint_sizes[1]:.3g} is outside its set too")
        if verdict.fault in PAIR and verdict.fault is not suspected:
            return Verdict(TestState.INCONCLUSIVE, IsolatedFault.NONE, 0.0, 0.0,
                           f"{verdict.reason}: not re-isolated within the pair")
        return verdict


TEST: FlowStep = FlowStep()
