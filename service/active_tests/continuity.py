"""The chambers' continuity over a standstill test, integrated over short windows, and its
structured residuals: one column per fault hypothesis (docs/fdi.md, "Active standstill
tests", the derivation).

Per window [a, b], with c = 1 / beta and V_i at the window's mean position, the healthy
model's residuals are

    R1 = c V1 (P1_b - P1_a) + A1 (x_b - x_a) - int Q1 + C_tm int (P1 - P2) + C_em1 int P1
    R2 = c V2 (P2_b - P2_a) - A2 (x_b - x_a) + int Q2 - C_tm int (P1 - P2) + C_em2 int P2

(Q1 into chamber 1, Q2 out of chamber 2). A fault of size s adds s times its column:
internal leakage (-int dP, +int dP), external leakage 1 (-int P1, 0), 2 (0, -int P2),
position drift (A1 T, -A2 T), a null shift (int dQ1/du, -int dQ2/du), a flow-gain factor
(int Q1c, -int Q2c) and a compliance factor (-c V1 dP1, -c V2 dP2). A pressure bias adds
nearly nothing: the rates do not see an offset.
"""

import itertools
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from service.active_tests.config import StandstillTestConfig
from service.active_tests.flows import ValveFlows
from service.config import ModelConfig

#: the hypotheses' names, in column order
HYPOTHESES = ("internal", "external_1", "external_2", "null_shift", "drift", "flow_gain",
              "compliance")
_INDEX = {h: i for i, h in enumerate(HYPOTHESES)}


def _half_width(lo: float, hi: float) -> float:
    return 0.5 * (hi - lo)


@dataclass(frozen=True, slots=True)
class Fit:
    """Each hypothesis's fitted size, its standard error and the whitened residual sum
    with it; ``rss_healthy`` without any."""

    sizes: dict[str, float]
    errors: dict[str, float]
    rss: dict[str, float]
    rss_healthy: float
    windows: int
    #: the flow gain and the compliance fitted together (the steps excite both: the
    #: steady speed pins the flow, the pressure's build-up at each step the compliance)
    joint_sizes: tuple[float, float] = (0.0, 0.0)
    joint_errors: tuple[float, float] = (float("inf"), float("inf"))
    joint_rss: float = float("inf")
    joint_correlation: float = 1.0

    def drop(self, h: str) -> float:
        """How much the hypothesis lowers the whitened residual sum."""
        return self.rss_healthy - self.rss[h]


class ContinuityWindows:
    """Accumulates the samples of one test into windows and fits the hypotheses."""

    def __init__(self, model: ModelConfig, tests: StandstillTestConfig, flows: ValveFlows,
                 period_s: float) -> None:
        self.model = model
        self.flows = flows
        self.period_s = period_s
        self.samples_per_window = max(2, round(tests.integration_window_s / period_s))
        beta = model.bulk_modulus_pa
        self.compliance = 1.0 / beta.nominal
        # the commissioned sets taken as +-2 standard deviations of the model's error
        self.compliance_sd = 0.5 * _half_width(1.0 / beta.max, 1.0 / beta.min) * beta.nominal
        q = model.flow_gain_m3_per_s_sqrt_pa
        self.flow_gain_sd = 0.5 * _half_width(q.min, q.max) / q.nominal
        self.leak = (model.internal_leakage_m3_per_s_pa, model.external_leakage_1_m3_per_s_pa,
                     model.external_leakage_2_m3_per_s_pa)
        self.leak_sd = tuple(0.5 * _half_width(b.min, b.max) for b in self.leak)
        self.pressure_noise = tests.pressure_noise_pa
        self.position_noise = tests.position_noise_m
        self.rows: list[tuple[float, ...]] = []
        #: the row index where each opening phase began (an opening and the closed valve
        #: after it make one whole-phase row, the sum of their rows)
        self.phase_starts: list[int] = []
        self._start: tuple[float, float, float] | None = None
        self._sums = np.zeros(10)
        self._x_sum = 0.0
        self._n = 0

    def add(self, position_m: float, p1_pa: float, p2_pa: float, spool: float,
            supply_pa: float) -> None:
        """One sample: the readings and the modelled spool at its time."""
        if self._start is not None and self._n >= self.samples_per_window:
            self._close(position_m, p1_pa, p2_pa)
        if self._start is None:
            self._start = (position_m, p1_pa, p2_pa)
            self._sums[:] = 0.0
            self._x_sum, self._n = 0.0, 0
        dt = self.period_s
        f = self.flows
        q1c, q2c = f.critical(spool, p1_pa, p2_pa, supply_pa)
        q1u, q2u = f.underlap(spool, p1_pa, p2_pa, supply_pa)
        n1, n2 = f.null_shift_column(p1_pa, p2_pa, supply_pa)
        s = self._sums
        s[0] += dt * (q1c + q1u)
        s[1] += dt * (q2c + q2u)
        s[2] += dt * q1c
        s[3] += dt * q2c
        s[4] += dt * (p1_pa - p2_pa)
        s[5] += dt * p1_pa
        s[6] += dt * p2_pa
        s[7] += dt * n1
        s[8] += dt * n2
        s[9] += dt * (abs(q1u) + abs(q2u))
        self._x_sum += position_m
        self._n += 1

    def _close(self, x_b: float, p1_b: float, p2_b: float) -> None:
        assert self._start is not None
        x_a, p1_a, p2_a = self._start
        m, c = self.model, self.compliance
        xm = self._x_sum / self._n
        v1 = m.volume_head_m3 + m.area_head_m2 * xm
        v2 = m.volume_rod_m3 - m.area_rod_m2 * xm
        iq1, iq2, iq1c, iq2c, idp, ip1, ip2, in1, in2, iqu = self._sums
        ctm, cem1, cem2 = (b.nominal for b in self.leak)
        a1, a2 = m.area_head_m2, m.area_rod_m2
        dp1, dp2, dx = p1_b - p1_a, p2_b - p2_a, x_b - x_a
        r1 = c * v1 * dp1 + a1 * dx - iq1 + ctm * idp + cem1 * ip1
        r2 = c * v2 * dp2 - a2 * dx + iq2 - ctm * idp + cem2 * ip2
        t = self._n * self.period_s
        sp, sx = self.pressure_noise, self.position_noise
        sd_ctm, sd_e1, sd_e2 = self.leak_sd
        # the readings' noise at both ends, and the commissioned sets' spread of the model
        var1 = (2.0 * (c * v1 * sp) ** 2 + 2.0 * (a1 * sx) ** 2
                + (self.compliance_sd * c * v1 * dp1) ** 2 + (self.flow_gain_sd * iq1c) ** 2
                + (sd_ctm * idp) ** 2 + (sd_e1 * ip1) ** 2 + (0.25 * iqu) ** 2)
        var2 = (2.0 * (c * v2 * sp) ** 2 + 2.0 * (a2 * sx) ** 2
                + (self.compliance_sd * c * v2 * dp2) ** 2 + (self.flow_gain_sd * iq2c) ** 2
                + (sd_ctm * idp) ** 2 + (sd_e2 * ip2) ** 2 + (0.25 * iqu) ** 2)
        self.rows.append((r1, r2, var1, var2,
                          -idp, idp, -ip1, 0.0, 0.0, -ip2, in1, -in2, a1 * t, -a2 * t,
                          iq1c, -iq2c, -c * v1 * dp1, -c * v2 * dp2))
        self._start = (x_b, p1_b, p2_b)
        self._sums[:] = 0.0
        self._x_sum, self._n = 0.0, 0

    def new_phase(self, opening: bool) -> None:
        """A phase begins at the next window (``opening``: the valve opened in it)."""
        if opening:
            self.phase_starts.append(len(self.rows))

    def _with_phase_rows(self) -> np.ndarray:
        """The windows, and per phase pair (an opening and the closed valve after it) the
        sum of its windows: the integrals add and the pressure and position differences
        telescope, so the sum is the continuity over the pair, whose compression term is
        small once the chambers have settled. It is what tells a lost flow (a deficit that
        stays) from a soft oil (a deficit while the pressure builds that comes back)."""
        a = np.asarray(self.rows)
        bounds = [*self.phase_starts, len(self.rows)]
        sums = [a[i:j].sum(axis=0) for i, j in itertools.pairwise(bounds)
                if j - i >= 2]
        return np.vstack([a, *sums]) if sums else a

    def fit(self, candidates: Iterable[str] = HYPOTHESES) -> Fit | None:
        """Each candidate hypothesis fitted alone (single-fault): None without a window."""
        if not self.rows:
            return None
        a = self._with_phase_rows()
        r = np.concatenate([a[:, 0], a[:, 1]])
        w = 1.0 / np.concatenate([a[:, 2], a[:, 3]])
        rss0 = float(np.sum(w * r * r))
        sizes, errors, rss = {}, {}, {}
        for h in candidates:
            i = 4 + 2 * _INDEX[h]
            phi = np.concatenate([a[:, i], a[:, i + 1]])
            info = float(np.sum(w * phi * phi))
            if info <= 0.0:
                sizes[h], errors[h], rss[h] = 0.0, float("inf"), rss0
                continue
            s = float(np.sum(w * phi * r)) / info
            sizes[h], errors[h] = s, info ** -0.5
            e = r - s * phi
            rss[h] = float(np.sum(w * e * e))
        return Fit(sizes, errors, rss, rss0, len(self.rows), *_joint(a, r, w))


def _joint(a: np.ndarray, r: np.ndarray, w: np.ndarray
           ) -> tuple[tuple[float, float], tuple[float, float], float, float]:
    """Flow gain and compliance fitted together: sizes, standard errors, residual sum,
    the correlation of the two estimates."""
    cols = []
    for h in ("flow_gain", "compliance"):
        i = 4 + 2 * _INDEX[h]
        cols.append(np.concatenate([a[:, i], a[:, i + 1]]))
    x = np.column_stack(cols)
    info = x.T @ (w[:, None] * x)
    if np.linalg.cond(info) > 1e12:
        return (0.0, 0.0), (float("inf"), float("inf")), float(np.sum(w * r * r)), 1.0
    cov = np.linalg.inv(info)
    theta = cov @ (x.T @ (w * r))
    e = r - x @ theta
    sd = (float(np.sqrt(cov[0, 0])), float(np.sqrt(cov[1, 1])))
    return ((float(theta[0]), float(theta[1])), sd, float(np.sum(w * e * e)),
            float(cov[0, 1] / (sd[0] * sd[1])))
