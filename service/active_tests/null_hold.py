"""The null hold: the valve at its identified null, the rod free (docs/fdi.md, "Active
standstill tests", "Null hold"). At rest the chambers' continuity has no motion term worth
the name: internal leakage moves fluid from one chamber to the other (P1 - P2 towards 0),
external leakage takes it out of one (its pressure falls, the sum V1 dP1 + V2 dP2 with it),
a shifted null feeds one chamber from supply and drains the other."""

from dataclasses import dataclass

from dbc.messages import IsolatedFault, StandstillTest
from service.active_tests.continuity import Fit
from service.active_tests.programs import Phase, TestContext, Verdict, judge

#: what the null hold tells apart (drift competes: the reading's motion at rest)
CANDIDATES = ("internal", "external_1", "external_2", "null_shift", "drift")


@dataclass(frozen=True, slots=True)
class NullHold:
    kind: StandstillTest = StandstillTest.NULL_HOLD
    candidates: tuple[str, ...] = CANDIDATES

    def phases(self, ctx: TestContext) -> tuple[Phase, ...]:
        return (Phase("null", ctx.tests.null_hold_s, 0.0),)

    def decide(self, fit: Fit | None, suspected: IsolatedFault, ctx: TestContext) -> Verdict:
        return judge(fit, self.candidates, suspected, ctx)[0]


TEST: NullHold = NullHold()
