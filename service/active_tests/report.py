"""What one active test found (the log's record of it, ``ehfdi report``'s panel)."""

from dataclasses import dataclass, field

from dbc.messages import IsolatedFault, StandstillTest, TestState


@dataclass(frozen=True, slots=True)
class TestReport:
    """One test, from its start to its verdict.

    ``outcome``: CONFIRMED, REISOLATED, NOT_CONFIRMED, INCONCLUSIVE or ABORTED;
    ``verdict`` the fault the test decided on (NONE: the axis as commissioned, or no
    decision); ``size`` its estimate in the fault's unit; ``confidence`` in [0, 1];
    ``motion_m`` the largest distance of the rod reading from where the test started;
    ``estimates`` the test's own figures (rates, fitted coefficients) by name."""

    kind: StandstillTest
    outcome: TestState
    requested_s: float
    started_s: float
    ended_s: float
    suspected: IsolatedFault
    verdict: IsolatedFault
    size: float
    confidence: float
    motion_m: float
    reason: str
    estimates: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, object]:
        return {"kind": self.kind.name, "outcome": self.outcome.name,
                "requested_s": self.requested_s, "started_s": self.started_s,
                "ended_s": self.ended_s, "suspected": self.suspected.name,
                "verdict": self.verdict.name, "size": self.size,
                "confidence": self.confidence, "motion_m": self.motion_m,
                "reason": self.reason, "estimates": dict(self.estimates)}
