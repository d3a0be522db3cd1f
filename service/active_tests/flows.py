"""The valve's spool and flows as the active tests model them (docs/fdi.md, "Active
standstill tests"): a second-order spool behind one period of transport delay, the
critical-land law with the identified flow gain, and the null-flow map's underlap edges."""

import math
from dataclasses import dataclass

#: substeps of the spool model per period (its 100 Hz dynamics against the 1 ms period)
SPOOL_SUBSTEPS = 4


@dataclass(slots=True)
class SpoolModel:
    """The spool position from the commands sent: the command sent at sample k acts over
    [t_k+1, t_k+2] (one period of transport delay), through a second-order lag of natural
    frequency ``omega_rad_per_s`` and damping ``damping``."""

    omega_rad_per_s: float
    damping: float
    period_s: float
    position: float = 0.0
    velocity: float = 0.0
    _sent: float = 0.0

    def start(self, command: float) -> None:
        """At rest at ``command`` (the hold before a test: the spool has followed it)."""
        self.position = self._sent = command
        self.velocity = 0.0

    def advance(self, sent: float) -> float:
        """The spool at this sample k, given ``sent`` the command sent at sample k-1: the
        period just ended [t_k-1, t_k] was driven by the one sent at k-2."""
        w, z = self.omega_rad_per_s, self.damping
        h = self.period_s / SPOOL_SUBSTEPS
        u = self._sent
        for _ in range(SPOOL_SUBSTEPS):  # semi-implicit Euler: stable for w h << 1
            self.velocity += h * (w * w * (u - self.position) - 2.0 * z * w * self.velocity)
            self.position += h * self.velocity
        self._sent = sent
        return self.position


def _root(dp: float) -> float:
    return math.sqrt(dp) if dp > 0.0 else 0.0


@dataclass(frozen=True, slots=True)
class ValveFlows:
    """Flows into chamber 1 and out of chamber 2 [m^3/s] at a spool position and the
    chamber pressures: the critical lands with ``flow_gain`` plus the underlap edges
    g_e lambda(x_v), lambda = max(1 - |x_v| / width, 0), of the null-flow map."""

    flow_gain: float
    conductances: tuple[float, float, float, float]  # g_PA, g_AT, g_PB, g_BT
    underlap_width: float
    return_pa: float

    def critical(self, xv: float, p1: float, p2: float, supply: float) -> tuple[float, float]:
        """The critical lands' flows (the flow gain's part)."""
        k, r = self.flow_gain, self.return_pa
        if xv >= 0.0:
            return k * xv * _root(supply - p1), k * xv * _root(p2 - r)
        return k * xv * _root(p1 - r), k * xv * _root(supply - p2)

    def underlap(self, xv: float, p1: float, p2: float, supply: float) -> tuple[float, float]:
        """The underlap edges' flows (the null-flow map's part)."""
        lam = 1.0 - abs(xv) / self.underlap_width
        if lam <= 0.0:
            return 0.0, 0.0
        g_pa, g_at, g_pb, g_bt = self.conductances
        r = self.return_pa
        q1 = lam * (g_pa * _root(supply - p1) - g_at * _root(p1 - r))
        q2 = lam * (g_bt * _root(p2 - r) - g_pb * _root(supply - p2))
        return q1, q2

    def null_shift_column(self, p1: float, p2: float, supply: float) -> tuple[float, float]:
        """d(q1, q2)/d(opening) of the critical lands at null, the two sides averaged (a
        shift of the null of either sign)."""
        k, r = self.flow_gain, self.return_pa
        return (0.5 * k * (_root(supply - p1) + _root(p1 - r)),
                0.5 * k * (_root(p2 - r) + _root(supply - p2)))
