"""The pressure-consistency check at a known state (docs/fdi.md, "Active standstill
tests", "Pressure consistency"): a bias offsets a reading but not its rate, so at rest
with the valve at null the chambers' continuity holds with the biased readings. The
check confirms the observer bank's bias when the rest is consistent (the reading is still
as the flows say: not a drift, not a leak) and reports the fault the rest shows when it is
not."""

from dataclasses import dataclass

from dbc.messages import IsolatedFault, StandstillTest, TestState
from service.active_tests.continuity import Fit
from service.active_tests.null_hold import CANDIDATES
from service.active_tests.programs import Phase, TestContext, Verdict, judge


@dataclass(frozen=True, slots=True)
class PressureConsistency:
    kind: StandstillTest = StandstillTest.PRESSURE_CONSISTENCY
    candidates: tuple[str, ...] = CANDIDATES

    def phases(self, ctx: TestContext) -> tuple[Phase, ...]:
        return (Phase("null", ctx.tests.null_hold_s, 0.0),)

    def decide(self, fit: Fit | None, suspected: IsolatedFault, ctx: TestContext) -> Verdict:
        verdict = judge(fit, self.candidates, suspected, ctx)[0]
        if verdict.outcome is TestState.NOT_CONFIRMED:
            # consistent at rest: the bias the bank isolated in motion stands (two
            # independent kinds of evidence: the bank's residuals, the rest's rates)
            return Verdict(TestState.CONFIRMED, suspected, 0.0, 1.0,
                           f"rest consistent ({verdict.reason}): the bias stands")
        return verdict


TEST = PressureConsistency()
