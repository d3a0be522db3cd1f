"""The records of the standstill tests' analysis (docs/standstill_tests.md)."""

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Refusal:
    """A parameter a test could not pin, and why."""

    test: str
    parameter: str
    reason: str


@dataclass(frozen=True, slots=True)
class DecaySignature:
    """The null-valve decay at one rod position: rates over the test [Pa/s, m/s]."""

    position_m: float
    p1_pa: float
    p2_pa: float
    dp1_dt_pa_per_s: float
    dp2_dt_pa_per_s: float
    dload_dt_pa_per_s: float
    velocity_m_per_s: float
    duration_s: float


@dataclass(frozen=True, slots=True)
class BulkModulus:
    """beta(p) from the blocked-port sweeps, per pressure bin, and the leakages fitted with
    it (both sweep directions separate the valve's flow, which turns, from the leakage)."""

    pressure_pa: list[float]
    bulk_modulus_pa: list[float]
    samples: list[int]
    internal_leakage_m3_per_s_pa: float
    external_leakage_1_m3_per_s_pa: float
    external_leakage_2_m3_per_s_pa: float
