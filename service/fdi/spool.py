"""The spool-follow check: with a valve that reports its spool position (the CiA 408
profile's 0x6301), a spool that does not follow its setpoint is seen directly.

The valve's spool follows its setpoint u as a second-order system,
x'' = w^2 (u - x) - 2 zeta w x', with w and zeta in the service's realism sets
(`realism.valve_natural_frequency_rad_per_s`, `realism.valve_damping_ratio`). The check
runs that model at the four corners of the (w, zeta) box and the nominal point, each
discretised exactly over one period with the setpoint held (zero-order hold, as the valve
applies it), driven by the setpoints the valve applied: the sample at t_k shows the
spool after the setpoint sent after the sample at t_k-2 (one period of RPDO latency,
docs/cia408.md, then one period of motion). The measured opening must lie within the
models' envelope widened by ``margin`` (constants below); outside it for ``persistence``
samples running, the spool is not following: an isolated valve fault.

For a second-order system whose step response is monotone in w and zeta over the box
(no crossing of the corner responses: true here, all five are within 1e-3 of each other
after 20 ms on the datasheet's steps), the corners bound every response inside it; the
margin covers the reading's resolution and what the box does not (a slightly nonlinear
spool, the phase of the valve's sampling within its own cycle).
"""

import numpy as np
from scipy.linalg import expm

from service.config import RealismConfig
from service.fdi.decision import FdiStatus

MARGIN = 0.03
"""[1] of the stroke: the envelope's slack. The widest underlap of the realism set (3 % of
the stroke) is where a real spool's opening and its flow part ways, and the vendors'
spool monitors default to a band of about that size (512/16384 = 3.1 %, docs/cia408.md);
the reading's resolution (1/16384) is far inside it."""

PERSISTENCE = 20
"""Samples outside the envelope in a row: 20 ms at 1 ms, shorter than the valve's own
monitor delay (30 ms by default), longer than a lost or late cycle's transient."""


class SpoolWatch:
    """The envelope of the spool models and the persistence count."""

    def __init__(self, realism: RealismConfig, period_s: float,
                 margin: float = MARGIN, persistence: int = PERSISTENCE) -> None:
        w, z = realism.valve_natural_frequency_rad_per_s, realism.valve_damping_ratio
        corners = [(w.nominal, z.nominal)] + [(wi, zi) for wi in (w.min, w.max)
                                              for zi in (z.min, z.max)]
        # per model (x, x') -> A (x, x') + B u: its coefficients, and its state; five
        # 2x2 models stepped as Python floats cost less than one numpy call per sample
        self._coef: list[tuple[float, float, float, float, float, float]] = []
        for wi, zi in corners:
            a = np.array([[0.0, 1.0, 0.0], [-wi * wi, -2.0 * zi * wi, wi * wi],
                          [0.0, 0.0, 0.0]])
            phi = expm(a * period_s)  # [x, x', u] with u held over the period
            self._coef.append((float(phi[0, 0]), float(phi[0, 1]), float(phi[1, 0]),
                               float(phi[1, 1]), float(phi[0, 2]), float(phi[1, 2])))
        self._pos = [0.0] * len(corners)
        self._vel = [0.0] * len(corners)
        self.margin = margin
        self.persistence = persistence
        # the setpoints sent after the last two samples: the older one acted over the
        # period before this sample, the newer one acts from this sample's SYNC
        self._sent_before = self._sent_last = 0.0
        self._outside = 0
        self.residual = 0.0
        #: the spool fault once reported (it stays reported)
        self.fault: FdiStatus | None = None
        """The distance of the last reading outside the envelope (0 inside)."""
        self.tripped_s: float | None = None

    def reset(self, spool: float = 0.0) -> None:
        """Restart with every model at ``spool`` at rest and no setpoint sent (after a gap,
        or while the valve is not ACTIVE: it then applies its hold setpoint)."""
        n = len(self._coef)
        self._pos = [spool] * n
        self._vel = [0.0] * n
        self._sent_before = self._sent_last = spool
        self._outside = 0

    def sent(self, setpoint: float) -> None:
        """The setpoint sent answering this sample (the valve applies it at the next SYNC)."""
        self._sent_before, self._sent_last = self._sent_last, min(max(setpoint, -1.0), 1.0)

    def update(self, t_s: float, spool: float, periods: int = 1) -> bool:
        """The reading ``spool`` at ``t_s``. True once, when the spool has been outside the
        envelope for ``persistence`` samples running."""
        u = self._sent_before
        pos, vel = self._pos, self._vel
        for _ in range(max(periods, 1)):
            for i, (a00, a01, a10, a11, b0, b1) in enumerate(self._coef):
                x, v = pos[i], vel[i]
                pos[i] = a00 * x + a01 * v + b0 * u
                vel[i] = a10 * x + a11 * v + b1 * u
        lo, hi = min(pos), max(pos)
        self.residual = max(lo - self.margin - spool, spool - hi - self.margin, 0.0)
        if self.residual > 0.0:
            self._outside += 1
        else:
            self._outside = 0
        if self._outside >= self.persistence and self.tripped_s is None:
            self.tripped_s = t_s
            return True
        return False
