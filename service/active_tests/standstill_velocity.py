"""The standstill velocity check (docs/fdi.md, "Active standstill tests", "Standstill
velocity"): the valve at null, the reading's velocity against the one the chambers' flows
allow. A drifting reading moves while the pressures say the rod is still: its column
(A1 T, -A2 T) is a motion the continuity does not see."""

from dataclasses import dataclass

from dbc.messages import IsolatedFault, StandstillTest
from service.active_tests.continuity import Fit
from service.active_tests.null_hold import CANDIDATES
from service.active_tests.programs import Phase, TestContext, Verdict, judge


@dataclass(frozen=True, slots=True)
class StandstillVelocity:
    kind: StandstillTest = StandstillTest.STANDSTILL_VELOCITY
    candidates: tuple[str, ...] = CANDIDATES

    def phases(self, ctx: TestContext) -> tuple[Phase, ...]:
        return (Phase("null", ctx.tests.null_hold_s, 0.0),)

    def decide(self, fit: Fit | None, suspected: IsolatedFault, ctx: TestContext) -> Verdict:
        # a drift is confirmed only when the test tells it from a leakage or a null shift
        # (the three columns lie within 10-15 degrees at rest): its correction moves the
        # axis, so the suspicion alone does not carry it
        return judge(fit, self.candidates, suspected, ctx, agree_when_alike=False)[0]


TEST: StandstillVelocity = StandstillVelocity()
