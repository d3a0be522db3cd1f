"""The null-flow map of the standstill tests: the pressure-gain staircase at the end stop,
and each control edge's underlap conductance fitted to it (docs/standstill_tests.md, B)."""

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import nnls

from service.commissioning.standstill import NullPoint, hydraulic_null
from service.commissioning.standstill_config import StandstillConfig
from service.commissioning.standstill_types import BulkModulus, Refusal
from service.config import ModelConfig

Arr = npt.NDArray[np.float64]

#: underlap widths tried (normalised spool travel): from finer than the staircase's step to
#: well beyond the widest underlap a servovalve has
WIDTH_GRID = np.geomspace(0.002, 0.2, 121)
#: steps with both pressures off the rails the fit needs: 2 equations each for the four
#: conductances and the width, with one step to spare
MIN_POINTS_INSIDE = 3


@dataclass(frozen=True, slots=True)
class NullMap:
    """command -> equilibrium P1, P2 (ports blocked by the stop), the hydraulic null, and
    the four edges' underlap conductances at null [m^3/(s sqrt(Pa))] closing linearly over
    ``underlap_width``; None where the fit was refused."""

    commands: list[float]
    p1_pa: list[float]
    p2_pa: list[float]
    settled: list[bool]
    #: the fitted valve's null (P1 = P2 from the edges alone), else the staircase's crossing
    hydraulic_null_command: float | None
    #: where the staircase's P1 - P2 crossed zero (None: it did not, with the rod held)
    pressure_crossing_command: float | None
    conductance_pa_m3_per_s_sqrt_pa: float | None = None
    conductance_at_m3_per_s_sqrt_pa: float | None = None
    conductance_pb_m3_per_s_sqrt_pa: float | None = None
    conductance_bt_m3_per_s_sqrt_pa: float | None = None
    underlap_width: float | None = None
    fit_rms_m3_per_s: float | None = None

    def as_dict(self) -> dict[str, object]:
        return {f: getattr(self, f) for f in NullMap.__slots__}


def _compliance(bulk: BulkModulus | None, model: ModelConfig, p: float) -> float:
    """1 / beta(p): the sweep's bins (nearest at the ends), or the model's nominal beta."""
    if bulk is None or not bulk.pressure_pa:
        return 1.0 / model.bulk_modulus_pa.nominal
    return float(np.interp(p, bulk.pressure_pa, [1.0 / b for b in bulk.bulk_modulus_pa]))


def _point_rows(config: StandstillConfig, model: ModelConfig, points: Sequence[NullPoint],
                sig: tuple[Arr, Arr, Arr], rates: tuple[Arr, Arr, Arr], c_tm: float,
                bulk: BulkModulus | None) -> Arr:
    """Per point and chamber: (chamber, u, s_supply, s_tank, rhs) of the flow balance
    lambda (g_supply s_supply - g_tank s_tank) = rhs (critical lands, leakage and the
    residual dP/dt moved to the right)."""
    x, _, _ = sig
    v, r1, r2 = rates
    kq = model.flow_gain_m3_per_s_sqrt_pa.nominal
    ps, pr = model.supply_pressure_pa, model.return_pressure_pa
    a1, a2 = model.area_head_m2, model.area_rod_m2
    em1 = bulk.external_leakage_1_m3_per_s_pa if bulk is not None else (
        model.external_leakage_1_m3_per_s_pa.nominal)
    em2 = bulk.external_leakage_2_m3_per_s_pa if bulk is not None else (
        model.external_leakage_2_m3_per_s_pa.nominal)
    n = config.stop.settle_window_samples
    rows = []
    for q in points:
        # the step's command shapes the samples up to last_sample + 2; centred rates whose
        # window stays inside
        end = q.last_sample + 2 - config.rate_window_samples // 2
        w = np.arange(max(end - n + 1, 0), end + 1)
        rr1, rr2, vv = (float(np.nanmean(r[w])) for r in (r1, r2, v))
        xm = float(np.mean(x[w]))
        up, un = max(q.command, 0.0), max(-q.command, 0.0)
        s1s, s1t = math.sqrt(max(ps - q.p1_pa, 0.0)), math.sqrt(max(q.p1_pa - pr, 0.0))
        s2s, s2t = math.sqrt(max(ps - q.p2_pa, 0.0)), math.sqrt(max(q.p2_pa - pr, 0.0))
        d = q.p1_pa - q.p2_pa
        rhs1 = ((model.volume_head_m3 + a1 * xm) * _compliance(bulk, model, q.p1_pa) * rr1
                + c_tm * d + em1 * q.p1_pa + a1 * vv - kq * up * s1s + kq * un * s1t)
        rhs2 = ((model.volume_rod_m3 - a2 * xm) * _compliance(bulk, model, q.p2_pa) * rr2
                - c_tm * d + em2 * q.p2_pa - a2 * vv - kq * un * s2s + kq * up * s2t)
        rows.append((1.0, q.command, s1s, s1t, rhs1))
        rows.append((2.0, q.command, s2s, s2t, rhs2))
    return np.array(rows)


def _fit_width(rows: Arr) -> tuple[float, Arr, float]:
    """The width of least residual over WIDTH_GRID, and the four conductances at it
    (non-negative least squares per chamber), and the residual's RMS [m^3/s]."""
    best: tuple[float, Arr, float] | None = None
    for width in WIDTH_GRID:
        lam = np.maximum(1.0 - np.abs(rows[:, 1]) / width, 0.0)
        g = np.zeros(4)
        sse = 0.0
        for ch in (1, 2):
            m = rows[:, 0] == ch
            a = np.column_stack([lam[m] * rows[m, 2], -lam[m] * rows[m, 3]])
            scale = np.maximum(np.sqrt(np.sum(a * a, axis=0)), 1e-300)
            sol, res = nnls(a / scale, rows[m, 4])
            g[2 * (ch - 1):2 * ch] = sol / scale
            sse += float(res) ** 2
        if best is None or sse < best[2]:
            best = (float(width), g, sse)
    assert best is not None
    return best[0], best[1], math.sqrt(best[2] / len(rows))


def fit_null_map(config: StandstillConfig, model: ModelConfig, points: Sequence[NullPoint],
                 sig: tuple[Arr, Arr, Arr], rates: tuple[Arr, Arr, Arr], c_tm: float,
                 bulk: BulkModulus | None, refusals: list[Refusal]
                 ) -> NullMap | None:
    """The staircase's map and its edge conductances (refusals appended to ``refusals``)."""
    if not points:
        refusals.append(Refusal("null_map", "pressure_gain", "the staircase did not run"))
        return None
    cmds = [q.command for q in points]
    crossing = hydraulic_null(cmds, [q.p1_pa - q.p2_pa for q in points])
    if crossing is None:
        refusals.append(Refusal("null_map", "pressure_crossing_command",
                                "P1 - P2 did not cross zero over the staircase"))
    for q in points:
        if not q.settled:
            refusals.append(Refusal("null_map", f"equilibrium at u = {q.command:+.4f}",
                                    "pressures did not settle (the flow balance uses the rate)"))
    out = NullMap(cmds, [q.p1_pa for q in points], [q.p2_pa for q in points],
                  [q.settled for q in points], crossing, crossing)
    ps, pr, margin = model.supply_pressure_pa, model.return_pressure_pa, config.analysis.rail_margin_pa
    inside = [q for q in points
              if all(pr + margin < p < ps - margin for p in (q.p1_pa, q.p2_pa))]
    if len(inside) < MIN_POINTS_INSIDE:
        refusals.append(Refusal("null_map", "underlap conductances",
                                f"fewer than {MIN_POINTS_INSIDE} staircase points off the rails: "
                                "lands critical or lapped at this staircase's resolution, or "
                                "the rod not held near the null"))
        if crossing is None:
            refusals.append(Refusal("null_map", "hydraulic_null_command",
                                    "neither a crossing nor an edge fit"))
        return out
    rows = _point_rows(config, model, points, sig, rates, c_tm, bulk)
    width, g, rms = _fit_width(rows)
    null = valve_null(model.flow_gain_m3_per_s_sqrt_pa.nominal, g, width)
    return NullMap(out.commands, out.p1_pa, out.p2_pa, out.settled, null, crossing,
                   float(g[0]), float(g[1]), float(g[2]), float(g[3]), width, rms)


def valve_null(kq: float, g: Arr, width: float) -> float:
    """The command at which the fitted valve alone (no piston leakage) holds P1 = P2 at
    blocked ports: each chamber sits at P_r + (P_s - P_r) G_P^2 / (G_P^2 + G_T^2), so P1 = P2
    where G_PA G_BT = G_PB G_AT; bisection over +-(width + 0.01), where the critical lands
    make the sign certain."""
    def f(u: float) -> float:
        lam = max(1.0 - abs(u) / width, 0.0)
        up, un = max(u, 0.0), max(-u, 0.0)
        pa, at = kq * up + g[0] * lam, kq * un + g[1] * lam
        pb, bt = kq * un + g[2] * lam, kq * up + g[3] * lam
        return float(pa * bt - pb * at)
    lo, hi = -(width + 0.01), width + 0.01
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if f(mid) > 0.0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)
