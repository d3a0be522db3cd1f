"""The pressure step (docs/fdi.md, "Active standstill tests", "Pressure step"): a short
spool pulse, then the valve closed. While the pulse accelerates the rod, and while the
closed chambers stop it, the rod's motion compresses the oil: c V1 dP1 = -A1 dx with the
valve shut, so the oil's compliance shows without the flow gain. Entrained air raises the
compliance (beta below its set), water lowers it (beta above)."""

from dataclasses import dataclass

from dbc.messages import IsolatedFault, StandstillTest
from service.active_tests.continuity import Fit
from service.active_tests.programs import Phase, TestContext, Verdict, judge

#: what the pressure step tells apart. Not the flow gain: a short pulse into soft oil
#: looks like a lost flow (the volume goes into compression at a pressure rise near the
#: readings' noise), measured on the datasheet axis with beta x 0.3 (docs/fdi.md)
CANDIDATES = ("compliance", "null_shift", "drift", "internal", "external_1", "external_2")


@dataclass(frozen=True, slots=True)
class PressureStep:
    kind: StandstillTest = StandstillTest.PRESSURE_STEP
    candidates: tuple[str, ...] = CANDIDATES

    def phases(self, ctx: TestContext) -> tuple[Phase, ...]:
        t = ctx.tests
        opening = max(2.0 * t.null_map.underlap_width,
                      ctx.opening_for_speed(t.pressure_pulse_speed_m_per_s))
        closed = t.closed_after_pulse_s
        return (Phase("null", t.between_steps_s, 0.0),
                Phase("pulse_out", t.pressure_pulse_s, opening), Phase("closed", closed, 0.0),
                Phase("pulse_back", t.pressure_pulse_s, -opening), Phase("closed", closed, 0.0))

    def decide(self, fit: Fit | None, suspected: IsolatedFault, ctx: TestContext) -> Verdict:
        return judge(fit, self.candidates, suspected, ctx)[0]


TEST = PressureStep()
