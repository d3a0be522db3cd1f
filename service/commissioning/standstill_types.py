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
    #: the same rows fitted with c(P) = 1 / beta_oil + a p_atm / P_abs^2: oil and a little
    #: isothermal air (a: its volume fraction at atmospheric pressure)
    oil_bulk_modulus_pa: float | None = None
    air_fraction: float = 0.0

    def at(self, pressure_pa: float) -> float | None:
        """beta at a gauge pressure from the oil-and-air fit (None without it) [Pa]."""
        if self.oil_bulk_modulus_pa is None:
            return None
        pabs = max(pressure_pa + 101325.0, 1000.0)
        return 1.0 / (1.0 / self.oil_bulk_modulus_pa + self.air_fraction * 101325.0 / pabs**2)
