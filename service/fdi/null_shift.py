"""The valve's hydraulic null from the command at rest (docs/fdi.md, "Valve null shift").

At rest (the rod still, the chamber pressures settled) chamber 1's continuity says the valve
delivers exactly what leaks out of it: Q1 = C_tm (P1 - P2) + C_em1 (P1 - P_r). The lapped
valve delivers Q1 = k_q (u - u_0) s(dP), with u_0 the spool position of the hydraulic null,
so the null is the command at rest less the opening the leakage needs:

    u_0 = u - Q1 / (k_q s(dP)),   dP = P_s - P1 (Q1 >= 0) or P1 - P_r (Q1 < 0).

A window is at rest when the position reading spans less than ``null_rest_band_m`` and the
command stays off the spool's limits (a saturated valve does not hold the rod: an end stop
or the load does, and the command says nothing about the null); the first
``null_settle_windows`` windows of each rest are skipped. The estimate is beyond the
healthy set when |u_0| exceeds the valve's healthy null offset plus what the leakage sets
leave open (the opening the largest healthy leakage needs); ``null_persistence_windows``
such windows in a row are a null shift, its size their mean.
"""

import math

from service.config import ModelConfig, NullShiftConfig

#: a command this close to the spool's limit (1) is saturated: no holding command
SATURATED = 0.999


class NullShiftCheck:
    """Rest windows of the command and the pressures, and the null each one gives."""

    def __init__(self, cfg: NullShiftConfig, model: ModelConfig, period_s: float) -> None:
        self.cfg = cfg
        self.window = max(1, round(cfg.null_window_s / period_s))
        self.kq = model.flow_gain_m3_per_s_sqrt_pa.nominal
        self.ps, self.pr = model.supply_pressure_pa, model.return_pressure_pa
        self.ctm = model.internal_leakage_m3_per_s_pa
        self.cem1 = model.external_leakage_1_m3_per_s_pa
        #: the last rest window's null estimate and its bound (None: none yet)
        self.last: tuple[float, float] | None = None
        self._sums = [0.0, 0.0, 0.0]  # command, P1, P2
        self._n = 0
        self._lo = self._hi = 0.0
        self._saturated = False
        self._rest_windows = 0  # rest windows in a row (this rest)
        self._beyond: list[float] = []  # the estimates beyond the set, in a row

    def restart(self) -> None:
        """Forget the windows (a restart, an outage, a compensation put in force)."""
        self._n = 0
        self._rest_windows = 0
        self._beyond.clear()

    def update(self, x: float, p1: float, p2: float, u: float) -> float | None:
        """One sample (``u``: the command the model sees in force); the null shift's size
        (fraction of the stroke) when it is confirmed at this sample, else None."""
        if self._n == 0:
            self._lo = self._hi = x
            self._sums[0] = self._sums[1] = self._sums[2] = 0.0
            self._saturated = False
        elif x < self._lo:
            self._lo = x
        elif x > self._hi:
            self._hi = x
        if abs(u) >= SATURATED:
            self._saturated = True
        s = self._sums
        s[0] += u
        s[1] += p1
        s[2] += p2
        self._n += 1
        if self._n < self.window:
            return None
        n, self._n = self._n, 0
        if self._hi - self._lo >= self.cfg.null_rest_band_m or self._saturated:
            self._rest_windows = 0
            return None
        self._rest_windows += 1
        if self._rest_windows <= self.cfg.null_settle_windows:
            return None
        null, bound = self.estimate(s[0] / n, s[1] / n, s[2] / n)
        self.last = (null, bound)
        if abs(null) <= bound:
            self._beyond.clear()
            return None
        self._beyond.append(null)
        if len(self._beyond) < self.cfg.null_persistence_windows:
            return None
        return sum(self._beyond) / len(self._beyond)

    def opening(self, flow_m3_per_s: float, p1: float) -> float:
        """The spool opening that delivers ``flow_m3_per_s`` into chamber 1 at P1."""
        drop = self.ps - p1 if flow_m3_per_s >= 0.0 else p1 - self.pr
        return flow_m3_per_s / (self.kq * math.sqrt(max(drop, 1e4)))

    def estimate(self, u: float, p1: float, p2: float) -> tuple[float, float]:
        """(the null's position, the bound of its healthy set) from a rest window's means."""
        dp, p1_out = p1 - p2, p1 - self.pr
        nominal = self.opening(self.ctm.nominal * dp + self.cem1.nominal * p1_out, p1)
        # the leakage sets: the openings of their corners, against the nominal one
        corners = [self.opening(c * dp + e * p1_out, p1)
                   for c in (self.ctm.min, self.ctm.max) for e in (self.cem1.min, self.cem1.max)]
        spread = max(abs(c - nominal) for c in corners)
        return u - nominal, self.cfg.healthy_null_offset + spread
