"""Analysis of the standstill tests: logged samples (and their phases, recovered by
replaying the state machine) in, :class:`StandstillResults` out (docs/standstill_tests.md).

Only measurements and the service's own model enter: the areas, volumes, supply and return
pressures and the identified flow gain of the critical lands.
"""

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from service.commissioning.standstill import StandstillSample, replay
from service.commissioning.standstill_config import StandstillConfig
from service.commissioning.standstill_null import NullMap, fit_null_map
from service.commissioning.standstill_types import BulkModulus, DecaySignature, Refusal
from service.config import ModelConfig

#: atmospheric pressure [Pa]: the pressures are gauge, the air sees P + P_ATM_PA
P_ATM_PA = 101325.0

Arr = npt.NDArray[np.float64]


@dataclass(slots=True)
class StandstillResults:
    """What the standstill tests measured, and what they could not."""

    stall_position_m: float | None = None
    #: the supply pressure the flows used: measured (median) or the model's [Pa]
    supply_pressure_pa: float | None = None
    bulk: BulkModulus | None = None
    null_map: NullMap | None = None
    decay: list[DecaySignature] = field(default_factory=list)
    aborted: str | None = None
    refusals: list[Refusal] = field(default_factory=list)

    def as_dict(self) -> dict[str, object]:
        """Plain floats, lists and strings (an axis profile's ``commissioning:`` entries)."""
        out: dict[str, object] = {"stall_position_m": self.stall_position_m,
                                  "supply_pressure_pa": self.supply_pressure_pa,
                                  "aborted": self.aborted}
        if self.bulk is not None:
            b = self.bulk
            out["bulk_modulus"] = {
                "pressure_pa": list(b.pressure_pa), "bulk_modulus_pa": list(b.bulk_modulus_pa),
                "samples": list(b.samples),
                "internal_leakage_m3_per_s_pa": b.internal_leakage_m3_per_s_pa,
                "external_leakage_1_m3_per_s_pa": b.external_leakage_1_m3_per_s_pa,
                "external_leakage_2_m3_per_s_pa": b.external_leakage_2_m3_per_s_pa,
                "oil_bulk_modulus_pa": b.oil_bulk_modulus_pa,
                "air_fraction": b.air_fraction,
            }
        if self.null_map is not None:
            out["null_map"] = self.null_map.as_dict()
        out["decay"] = [{k: float(getattr(d, k)) for k in DecaySignature.__slots__}
                        for d in self.decay]
        out["refusals"] = [{"test": r.test, "parameter": r.parameter, "reason": r.reason}
                           for r in self.refusals]
        return out


def centred_slope(t_s: Arr, y: Arr, half: int) -> Arr:
    """Least-squares slope of ``y`` over 2 half + 1 samples centred on each sample (NaN
    where the window does not fit)."""
    n = len(y)
    out = np.full(n, np.nan)
    if n < 2 * half + 1:
        return out
    k = np.arange(-half, half + 1, dtype=float)
    w = k / float(np.sum(k * k))
    dt = float(np.median(np.diff(t_s)))
    out[half:n - half] = np.convolve(y, w[::-1], mode="valid") / dt
    return out


def analyse(config: StandstillConfig, model: ModelConfig,
            samples: Sequence[StandstillSample],
            run_model: ModelConfig | None = None) -> StandstillResults:
    """Replay the state machine over the log (checking its commands; ``run_model``: the
    model the run was made with, default ``model``), then each test with ``model`` (the
    identified one)."""
    phases, tests = replay(config, run_model if run_model is not None else model, samples)
    samples = samples[:len(phases)]
    res = StandstillResults(stall_position_m=tests.stall_position_m, aborted=tests.abort_reason)
    supply = [s.supply_pa for s in samples]
    if supply and all(v is not None and math.isfinite(v) for v in supply):
        # a supply transducer at the valve: its median over the log replaces the model's set
        # point in the flows (the droop at the tests' small flows is negligible)
        res.supply_pressure_pa = float(np.median(np.array(supply, dtype=float)))
        model = dataclasses.replace(model, supply_pressure_pa=res.supply_pressure_pa)
    else:
        res.supply_pressure_pa = model.supply_pressure_pa
    t = np.array([s.t_s for s in samples])
    x = np.array([s.position_m for s in samples])
    p1 = np.array([s.p1_pa for s in samples])
    p2 = np.array([s.p2_pa for s in samples])
    u = np.array([math.nan if s.command is None else s.command for s in samples])
    half = config.rate_window_samples // 2
    rates = (centred_slope(t, x, half), centred_slope(t, p1, half), centred_slope(t, p2, half))
    if tests.stall_position_m is None:
        res.refusals.append(Refusal("end_stop", "stall_position_m",
                                    "never stalled: " + (tests.abort_reason or "no stop")))
        return res
    res.bulk = _bulk(config, model, phases, (x, p1, p2, u), rates, res.refusals)
    leak = res.bulk.internal_leakage_m3_per_s_pa if res.bulk is not None else (
        model.internal_leakage_m3_per_s_pa.nominal)
    res.null_map = fit_null_map(config, model, tests.null_points, (x, p1, p2), rates, leak,
                                res.bulk, res.refusals)
    res.decay = _decay(config, phases, (t, x, p1, p2), res.refusals)
    return res


def _segment(phases: Sequence[str], name: str) -> npt.NDArray[np.int64]:
    return np.flatnonzero(np.array([p == name for p in phases], dtype=bool))


def _valve_flow(model: ModelConfig, u: float, p1: Arr, p2: Arr) -> tuple[Arr, Arr]:
    """Critical-land flows into chamber 1 and out of chamber 2 at opening u [m^3/s]."""
    kq = model.flow_gain_m3_per_s_sqrt_pa.nominal
    ps, pr = model.supply_pressure_pa, model.return_pressure_pa
    if u >= 0.0:
        d1, d2 = ps - p1, p2 - pr
    else:
        d1, d2 = p1 - pr, ps - p2
    return (kq * u * np.sqrt(np.maximum(d1, 0.0)), kq * u * np.sqrt(np.maximum(d2, 0.0)))


def _sweep_rows(config: StandstillConfig, model: ModelConfig, idx: npt.NDArray[np.int64],
                sig: tuple[Arr, Arr, Arr, Arr], rates: tuple[Arr, Arr, Arr]
                ) -> list[tuple[int, float, float, float, float, float]]:
    """Rows (chamber, pressure, V dP/dt, leak regressors P1 - P2 and P_i, flow) of one
    sweep, spool settled and pressures off the rails."""
    x, p1, p2, u = sig
    v, r1, r2 = rates
    # the command of sample k acts over [t_k+1, t_k+2]: the sweep's flow shapes samples
    # idx[0] + 2 ... idx[-1] + 2; a centred rate needs its whole window inside, spool settled
    half = config.rate_window_samples // 2
    first = idx[0] + 2 + config.analysis.spool_settle_samples + half
    keep = idx[(idx >= first) & (idx <= idx[-1] + 2 - half)]
    keep = keep[np.isfinite(r1[keep]) & np.isfinite(r2[keep]) & np.isfinite(v[keep])]
    cmd = float(u[idx[0]])
    q1, q2 = _valve_flow(model, cmd, p1[keep], p2[keep])
    a1, a2 = model.area_head_m2, model.area_rod_m2
    vol1 = model.volume_head_m3 + a1 * x[keep]
    vol2 = model.volume_rod_m3 - a2 * x[keep]
    lo = model.return_pressure_pa + config.analysis.rail_margin_pa
    hi = model.supply_pressure_pa - config.analysis.rail_margin_pa
    # a chamber whose pressure no longer moves (the valve's flow balanced by leakage) tells
    # nothing of its compliance, and its rate's noise would bias the fit (errors in the
    # regressor): kept only while the compression flow is a fair share of the valve's
    c0, share = 1.0 / model.bulk_modulus_pa.nominal, config.analysis.sweep_min_flow_share
    rows = []
    for j, k in enumerate(keep):
        d = p1[k] - p2[k]
        if lo < p1[k] < hi and abs(vol1[j] * r1[k] * c0) > share * abs(q1[j]):
            rows.append((1, p1[k], vol1[j] * r1[k], d, p1[k], q1[j] - a1 * v[k]))
        if lo < p2[k] < hi and abs(vol2[j] * r2[k] * c0) > share * abs(q2[j]):
            rows.append((2, p2[k], vol2[j] * r2[k], -d, p2[k], -q2[j] + a2 * v[k]))
    return rows


def _bulk(config: StandstillConfig, model: ModelConfig, phases: Sequence[str],
          sig: tuple[Arr, Arr, Arr, Arr], rates: tuple[Arr, Arr, Arr],
          refusals: list[Refusal]) -> BulkModulus | None:
    """V c(P) dP/dt + leakage = valve flow - A v per chamber and sample, c = 1 / beta
    piecewise constant over pressure bins, solved with C_tm, C_em1, C_em2 by least squares;
    and c(P) = 1 / beta_oil + a p_atm / P_abs^2 (oil with a little isothermal air) fitted to
    the same rows."""
    rows: list[tuple[int, float, float, float, float, float]] = []
    for name in ("sweep_release", "sweep_press"):
        idx = _segment(phases, name)
        if len(idx) > config.analysis.spool_settle_samples + config.rate_window_samples + 2:
            rows += _sweep_rows(config, model, idx, sig, rates)
    if len(rows) < config.analysis.bulk_min_samples:
        refusals.append(Refusal("bulk_modulus", "bulk_modulus_pa",
                                "too few sweep samples off the rails"))
        return None
    arr = np.array(rows)
    width = config.analysis.bulk_bin_width_pa
    bins = np.floor(arr[:, 1] / width).astype(int)
    used = [int(b) for b in np.unique(bins) if np.sum(bins == b) >= config.analysis.bulk_min_samples]
    if not used:
        refusals.append(Refusal("bulk_modulus", "bulk_modulus_pa", "no pressure bin filled"))
        return None
    arr, bins = arr[np.isin(bins, used)], bins[np.isin(bins, used)]
    sol = _solve(np.column_stack([np.where(bins == b, arr[:, 2], 0.0) for b in used]), arr)
    pressures, betas, counts = [], [], []
    for j, b in enumerate(used):
        if sol[j] <= 0.0:
            refusals.append(Refusal("bulk_modulus", f"bin {(b + 0.5) * width:.0f} Pa",
                                    "non-positive compliance fitted"))
            continue
        pressures.append(float(np.mean(arr[bins == b, 1])))  # where the bin's data lie
        betas.append(float(1.0 / sol[j]))
        counts.append(int(np.sum(bins == b)))
    pabs = arr[:, 1] + P_ATM_PA
    air = _solve(np.column_stack([arr[:, 2], arr[:, 2] * P_ATM_PA / pabs**2]), arr)
    oil = float(1.0 / air[0]) if air[0] > 0.0 else None
    if oil is None:
        refusals.append(Refusal("bulk_modulus", "oil_bulk_modulus_pa",
                                "non-positive oil compliance fitted"))
    return BulkModulus(pressures, betas, counts, float(sol[-3]), float(sol[-2]), float(sol[-1]),
                       oil, float(air[1]))


def _solve(compliance_columns: Arr, arr: Arr) -> Arr:
    """Least squares of the rows ``arr`` (chamber, P, V dP/dt, P1 - P2 sign, P_i, flow) with
    the given compliance columns and C_tm, C_em1, C_em2 appended; columns scaled to unit
    norm first."""
    a = np.column_stack([compliance_columns, arr[:, 3], np.where(arr[:, 0] == 1, arr[:, 4], 0.0),
                         np.where(arr[:, 0] == 2, arr[:, 4], 0.0)])
    scale = np.maximum(np.sqrt(np.sum(a * a, axis=0)), 1e-300)
    sol: Arr = np.linalg.lstsq(a / scale, arr[:, 5], rcond=None)[0] / scale
    return sol


def _decay(config: StandstillConfig, phases: Sequence[str], sig: tuple[Arr, Arr, Arr, Arr],
           refusals: list[Refusal]) -> list[DecaySignature]:
    """Per decay position: straight-line rates of P1, P2, P1 - P2 and x over the test."""
    t, x, p1, p2 = sig
    out = []
    for j in range(len(config.decay.decay_positions_m)):
        idx = _segment(phases, f"decay[{j}]")
        idx = idx[1 + config.analysis.spool_settle_samples:]
        if len(idx) < config.rate_window_samples:
            refusals.append(Refusal("decay", f"position {j}", "the test did not run"))
            continue
        tt = t[idx] - t[idx[0]]

        def rate(y: Arr, tt: Arr = tt) -> float:
            return float(np.polyfit(tt, y, 1)[0])
        out.append(DecaySignature(
            float(np.mean(x[idx])), float(np.mean(p1[idx])), float(np.mean(p2[idx])),
            rate(p1[idx]), rate(p2[idx]), rate(p1[idx] - p2[idx]), rate(x[idx]),
            float(tt[-1])))
    return out
