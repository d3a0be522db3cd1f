"""The pressure-consistency check at a known state (docs/fdi.md, "Active standstill
tests", "Pressure consistency"): a bias offsets a reading but not its rate, so at rest
with the valve at null the chambers' continuity holds with the biased readings. The
check rules out a drift and a leak when the rest is consistent (the reading is still as
the flows say), which leaves the observer bank's bias standing unconfirmed, and reports the
fault the rest shows when it is not consistent."""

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
            # consistent at rest: not a drift, not a leak; but an offset has no rate, so
            # the rest cannot confirm the bias either (a zero check needs the system
            # depressurised): the bank's isolation stays reported, unconfirmed
            return Verdict(TestState.INCONCLUSIVE, suspected, 0.0, verdict.confidence,
                           f"rest consistent ({verdict.reason}): not a drift or a leak; "
                           "a bias has no rate to confirm it by")
        return verdict


TEST: PressureConsistency = PressureConsistency()
