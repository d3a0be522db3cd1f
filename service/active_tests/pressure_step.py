"""The pressure step (docs/fdi.md, "Active standstill tests", "Pressure step"): the flow
step's two steps, then a short pulse each way with the valve closed after it. At each
step's start the pressure builds at Q / (c V) before the rod moves; the steady speed that
follows is Q / A. A soft oil (air) builds the pressure slower at the full flow; a lost flow
gain builds it slower and also moves the rod slower. So the flow gain and the compliance
are fitted together, and the compliance decides: beta below its set is air, above it
water; a flow gain outside its set with the compliance inside is a valve gain loss."""

from dataclasses import dataclass

from dbc.messages import IsolatedFault, StandstillTest, TestState
from service.active_tests import flow_step
from service.active_tests.continuity import Fit
from service.active_tests.programs import (
    Phase,
    TestContext,
    Verdict,
    judge,
    outside_set,
    reported_size,
)

#: the flow gain and the compliance are told apart only when their joint estimates
#: correlate less than this: within the 0.5 mm motion budget a soft oil's step never
#: reaches its steady speed, and then a lost flow and a soft oil trade off (measured:
#: -0.9 and more on the datasheet axis with beta x 0.3; docs/fdi.md)
MAX_CORRELATION = 0.8
#: what the pressure step tells apart besides the flow gain and compliance pair
CANDIDATES = ("compliance", "flow_gain", "null_shift", "drift", "internal", "external_1",
              "external_2")


@dataclass(frozen=True, slots=True)
class PressureStep:
    kind: StandstillTest = StandstillTest.PRESSURE_STEP
    candidates: tuple[str, ...] = CANDIDATES

    def phases(self, ctx: TestContext) -> tuple[Phase, ...]:
        t = ctx.tests
        opening = max(2.0 * t.null_map.underlap_width,
                      ctx.opening_for_speed(t.pressure_pulse_speed_m_per_s))
        closed = t.closed_after_pulse_s
        return (*flow_step.TEST.phases(ctx),
                Phase("pulse_out", t.pressure_pulse_s, opening), Phase("closed", closed, 0.0),
                Phase("pulse_back", t.pressure_pulse_s, -opening), Phase("closed", closed, 0.0))

    def decide(self, fit: Fit | None, suspected: IsolatedFault, ctx: TestContext) -> Verdict:
        verdict = judge(fit, self.candidates, suspected, ctx)[0]
        if fit is None or fit.windows < 3:
            return verdict
        (gain, compliance), (gain_sd, compliance_sd) = fit.joint_sizes, fit.joint_errors
        cfg = ctx.tests
        # what the pair explains beyond the flow gain alone: the compliance's own share
        own = fit.rss["flow_gain"] - fit.joint_rss
        pair = fit.rss_healthy - fit.joint_rss
        others = [h for h in self.candidates if h not in ("compliance", "flow_gain")]
        best_other = min(fit.rss[h] for h in others)
        if pair < cfg.significance or best_other <= fit.joint_rss:
            return verdict  # the pair explains nothing, or another fault explains more
        if abs(fit.joint_correlation) > MAX_CORRELATION:
            return Verdict(TestState.INCONCLUSIVE, IsolatedFault.NONE, 0.0, 0.0,
                           f"flow gain {gain:+.3g} and compliance {compliance:.3g} trade off "
                           f"(correlation {fit.joint_correlation:+.2f}): a lost flow or a "
                           "soft oil")
        if own >= cfg.significance and outside_set("compliance", compliance, compliance_sd,
                                                   ctx):
            fault = (IsolatedFault.CONTAMINATION_AIR if compliance > 0.0
                     else IsolatedFault.CONTAMINATION_WATER)
            if fault is not suspected:
                return _undecided(fault, suspected, compliance, gain)
            outcome = TestState.CONFIRMED
            return Verdict(outcome, fault, reported_size("compliance", compliance, ctx.model),
                           min(1.0, own / pair),
                           f"compliance {compliance:.3g} +- {compliance_sd:.2g} with the flow "
                           f"gain {gain:+.3g} +- {gain_sd:.2g} fitted together")
        if outside_set("flow_gain", gain, gain_sd, ctx):
            if suspected is not IsolatedFault.VALVE_GAIN_LOSS:
                return _undecided(IsolatedFault.VALVE_GAIN_LOSS, suspected, compliance, gain)
            outcome = TestState.CONFIRMED
            return Verdict(outcome, IsolatedFault.VALVE_GAIN_LOSS,
                           reported_size("flow_gain", gain, ctx.model), 1.0 - own / pair,
                           f"flow gain {gain:+.3g} +- {gain_sd:.2g}, compliance "
                           f"{compliance:.3g} inside its set")
        return Verdict(TestState.NOT_CONFIRMED, IsolatedFault.NONE, 0.0, 0.0,
                       f"as commissioned: compliance {compliance:.3g}, flow gain {gain:+.3g} "
                       "fitted together inside their sets")


def _undecided(found: IsolatedFault, suspected: IsolatedFault, compliance: float,
               gain: float) -> Verdict:
    """Within the pair (air, water, a lost flow gain) the test only confirms: on a soft
    oil it has been seen to name a stiffer one and a lost flow (docs/fdi.md), so a verdict
    of another member of the pair is not trusted to re-isolate."""
    return Verdict(TestState.INCONCLUSIVE, IsolatedFault.NONE, 0.0, 0.0,
                   f"the fit points to {found.name}, not the suspected {suspected.name} "
                   f"(compliance {compliance:.3g}, flow gain {gain:+.3g}): not re-isolated "
                   "within the pair")


TEST: PressureStep = PressureStep()
