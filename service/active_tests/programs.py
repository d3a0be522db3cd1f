"""What every active test shares: its phases, what it knows of the axis, its verdict, and
the decision over the continuity fit's hypotheses (docs/fdi.md, "Active standstill tests",
"The decision rule")."""

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from dbc.messages import IsolatedFault, StandstillTest, TestState
from service.active_tests.config import StandstillTestConfig
from service.active_tests.continuity import Fit
from service.config import FdiConfig, ModelConfig

#: the fault each hypothesis of the fit stands for (compliance: by its sign, see fault_of)
HYPOTHESIS_FAULT = {"internal": IsolatedFault.INTERNAL_LEAKAGE,
                    "external_1": IsolatedFault.EXTERNAL_LEAKAGE_1,
                    "external_2": IsolatedFault.EXTERNAL_LEAKAGE_2,
                    "null_shift": IsolatedFault.VALVE_NULL_SHIFT,
                    "drift": IsolatedFault.POSITION_SENSOR_DRIFT,
                    "flow_gain": IsolatedFault.VALVE_GAIN_LOSS}
#: a size beyond its set edge by this many standard errors counts as outside the set
EDGE_SIGMAS = 2.0
#: hypotheses within this share of what the best explains are alike: the data cannot
#: tell them apart (the null hold's internal leakage, null shift and drift columns differ
#: by a few per cent on a single-rod cylinder; an external path's by far more)
ALIKE_SHARE = 0.1


@dataclass(frozen=True, slots=True)
class Phase:
    """One phase of a test: ``opening`` is the valve command relative to the identified
    null for ``duration_s`` (None: the position loop holds the paused reference)."""

    name: str
    duration_s: float
    opening: float | None


@dataclass(frozen=True, slots=True)
class TestContext:
    """What a test knows of the axis: the service's model (its commissioned sets), the
    tests' settings and the detectors' (their floors), the supply in force."""

    model: ModelConfig
    tests: StandstillTestConfig
    fdi: FdiConfig
    supply_pa: float
    #: faults already in the model (a first fault's identified size is in ``model``):
    #: a second fault's test does not name them again
    known: tuple[IsolatedFault, ...] = ()

    def opening_for_speed(self, speed_m_per_s: float) -> float:
        """The opening that moves a healthy rod at ``speed_m_per_s``: with half the supply
        across each land, A1 v = k_q u sqrt(P_s / 2)."""
        m = self.model
        flow = m.area_head_m2 * speed_m_per_s
        return flow / (m.flow_gain_m3_per_s_sqrt_pa.nominal * math.sqrt(0.5 * self.supply_pa))


def with_known(model: ModelConfig, known: tuple[tuple[IsolatedFault, float], ...]
               ) -> ModelConfig:
    """``model`` with the faults already isolated and held in it at their identified sizes
    (a leakage's coefficient, the bulk modulus, the flow gain's factor): the test of a
    second fault is judged against the axis as it now is."""
    for fault, size in known:
        if not math.isfinite(size) or size <= 0.0:
            continue
        field = {IsolatedFault.INTERNAL_LEAKAGE: "internal_leakage_m3_per_s_pa",
                 IsolatedFault.EXTERNAL_LEAKAGE_1: "external_leakage_1_m3_per_s_pa",
                 IsolatedFault.EXTERNAL_LEAKAGE_2: "external_leakage_2_m3_per_s_pa",
                 IsolatedFault.CONTAMINATION_AIR: "bulk_modulus_pa",
                 IsolatedFault.CONTAMINATION_WATER: "bulk_modulus_pa"}.get(fault)
        if field is not None:
            b = getattr(model, field)
            model = dataclasses.replace(model, **{field: dataclasses.replace(
                b, nominal=size, min=min(b.min, size), max=max(b.max, size))})
        elif fault is IsolatedFault.VALVE_GAIN_LOSS:
            b = model.flow_gain_m3_per_s_sqrt_pa
            k = b.nominal * size
            model = dataclasses.replace(model, flow_gain_m3_per_s_sqrt_pa=dataclasses.replace(
                b, nominal=k, min=min(b.min, k), max=max(b.max, k)))
    return model


@dataclass(frozen=True, slots=True)
class Verdict:
    outcome: TestState
    fault: IsolatedFault
    size: float
    confidence: float
    reason: str


class StandstillTestProgram(Protocol):
    @property
    def kind(self) -> StandstillTest: ...

    @property
    def candidates(self) -> tuple[str, ...]: ...

    def phases(self, ctx: TestContext) -> tuple[Phase, ...]:
        """The test's open-loop phases."""
        ...

    def decide(self, fit: Fit | None, suspected: IsolatedFault, ctx: TestContext) -> Verdict:
        """The verdict from the fit over the test's samples."""
        ...


def hypothesis_of(fault: IsolatedFault) -> str | None:
    """The fit's hypothesis of a fault (None: the fit has none)."""
    if fault in (IsolatedFault.CONTAMINATION_AIR, IsolatedFault.CONTAMINATION_WATER):
        return "compliance"
    return next((h for h, f in HYPOTHESIS_FAULT.items() if f is fault), None)


def fault_of(hypothesis: str, size: float) -> IsolatedFault:
    if hypothesis == "compliance":
        return (IsolatedFault.CONTAMINATION_AIR if size > 0.0
                else IsolatedFault.CONTAMINATION_WATER)
    return HYPOTHESIS_FAULT[hypothesis]


def outside_set(hypothesis: str, size: float, error: float, ctx: TestContext) -> bool:
    """The fitted size lies beyond the healthy set the commissioning left (by EDGE_SIGMAS
    standard errors), in the direction of a catalogued fault."""
    m, f = ctx.model, ctx.fdi
    lo, hi = size - EDGE_SIGMAS * error, size + EDGE_SIGMAS * error
    if hypothesis == "internal":
        b = m.internal_leakage_m3_per_s_pa
        return lo > b.max - b.nominal
    if hypothesis in ("external_1", "external_2"):
        b = (m.external_leakage_1_m3_per_s_pa if hypothesis == "external_1"
             else m.external_leakage_2_m3_per_s_pa)
        return lo > b.max - b.nominal
    if hypothesis == "null_shift":
        edge = ctx.tests.null_map.tolerance
        return lo > edge or hi < -edge
    if hypothesis == "drift":
        edge = f.drift.drift_threshold_m_per_s
        return lo > edge or hi < -edge
    if hypothesis == "flow_gain":
        q = m.flow_gain_m3_per_s_sqrt_pa
        return hi < q.min / q.nominal - 1.0
    if hypothesis == "compliance":
        b = m.bulk_modulus_pa
        return lo > b.nominal / b.min - 1.0 or hi < b.nominal / b.max - 1.0
    raise ValueError(f"unknown hypothesis {hypothesis!r}")


def reported_size(hypothesis: str, size: float, model: ModelConfig) -> float:
    """The fitted size in the isolated fault's unit (FAULT_ESTIMATE)."""
    if hypothesis == "internal":
        return model.internal_leakage_m3_per_s_pa.nominal + size
    if hypothesis == "external_1":
        return model.external_leakage_1_m3_per_s_pa.nominal + size
    if hypothesis == "external_2":
        return model.external_leakage_2_m3_per_s_pa.nominal + size
    if hypothesis == "flow_gain":
        return 1.0 + size
    if hypothesis == "compliance":
        return model.bulk_modulus_pa.nominal / max(1.0 + size, 1e-3)
    return size


def judge(fit: Fit | None, candidates: Sequence[str], suspected: IsolatedFault,
          ctx: TestContext, agree_when_alike: bool = True) -> tuple[Verdict, str | None]:
    """The decision rule shared by the tests (docs/fdi.md): the candidate that lowers the
    whitened residual sum most wins if it does so significantly, lies outside its healthy
    set, and the runner-up leaves at least ``1 - distinct_ratio`` of what it explains
    unexplained (the confidence); else the axis is as commissioned (NOT_CONFIRMED) or the
    test cannot tell (INCONCLUSIVE). ``agree_when_alike``: a suspicion among hypotheses
    the test cannot tell apart is confirmed (off where a wrong confirmation would move the
    axis: a drift's correction). Also returns the winning hypothesis (None: none)."""
    cfg = ctx.tests
    known = {hypothesis_of(f) for f in ctx.known}
    candidates = [h for h in candidates if h not in known]
    if fit is None or fit.windows < 3 or not candidates:
        return Verdict(TestState.INCONCLUSIVE, IsolatedFault.NONE, 0.0, 0.0,
                       "too few samples"), None
    ranked = sorted(candidates, key=lambda h: fit.rss[h])
    best = ranked[0]
    explained = fit.drop(best)
    significant = explained >= cfg.significance
    if not significant or not outside_set(best, fit.sizes[best], fit.errors[best], ctx):
        why = (f"best {best} explains {explained:.3g} (needs {cfg.significance:g})"
               if not significant else f"{best} {fit.sizes[best]:.3g} inside its set")
        return Verdict(TestState.NOT_CONFIRMED, IsolatedFault.NONE, 0.0,
                       max(0.0, 1.0 - explained / max(cfg.significance, 1e-12)),
                       f"as commissioned: {why}"), None
    second = ranked[1] if len(ranked) > 1 else None
    confidence = 1.0
    if second is not None:
        confidence = min(1.0, max(0.0, (fit.rss[second] - fit.rss[best]) / explained))
    fault = fault_of(best, fit.sizes[best])
    size = reported_size(best, fit.sizes[best], ctx.model)
    if confidence < 1.0 - cfg.distinct_ratio:
        # the test cannot tell the best from the runner-up: it still confirms the
        # suspicion when that is one of the alike hypotheses and lies outside its set (the
        # in-motion detector and the test agree; the test rules out the others)
        mine = hypothesis_of(suspected)
        alike = [h for h in ranked if fit.rss[h] - fit.rss[best] <= ALIKE_SHARE * explained]
        if (agree_when_alike and mine in alike and fit.drop(mine) >= cfg.significance
                and outside_set(mine, fit.sizes[mine], fit.errors[mine], ctx)
                and fault_of(mine, fit.sizes[mine]) is suspected):
            return Verdict(TestState.CONFIRMED, suspected,
                           reported_size(mine, fit.sizes[mine], ctx.model), confidence,
                           f"{mine} {fit.sizes[mine]:.3g} among the alike "
                           f"{', '.join(alike)}: agrees with the suspicion"), mine
        return Verdict(TestState.INCONCLUSIVE, fault, size, confidence,
                       f"{best} and {second} alike (confidence {confidence:.2f})"), best
    outcome = TestState.CONFIRMED if fault is suspected else TestState.REISOLATED
    return Verdict(outcome, fault, size, confidence,
                   f"{best} {fit.sizes[best]:.3g} +- {fit.errors[best]:.2g}, "
                   f"confidence {confidence:.2f}"), best
