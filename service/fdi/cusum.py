"""Change detection at a designed false-alarm rate: the two-sided CUSUM of a whitened
residual, its threshold computed from a wanted mean time between false alarms
(docs/fdi.md, "CUSUM at a designed false-alarm rate").

For a residual whitened to z ~ N(0, 1) while healthy (its learnt mean removed, divided by
its learnt spread, one value per decorrelated interval), the upper statistic is

    g+_n = max(0, g+_{n-1} + z_n - k),   alarm when g+_n > h,

and the lower one the same on -z. ``k`` is half the shift the detector is designed for (in
sigmas); ``h`` follows from the wanted run length between false alarms. Siegmund's
approximation of the healthy average run length of one side,

    ARL0(h, k) = (exp(2 k b) - 2 k b - 1) / (2 k^2),   b = h + 1.166,

is inverted for h; the two sides alarm independently, so each side is designed for twice
the wanted run length of the pair. The detection delay for a shift of ``delta`` sigmas is
the same formula with k replaced by k - delta (Siegmund, via Basseville and Nikiforov,
"Detection of Abrupt Changes", section 5.2).
"""

import math

from scipy.optimize import brentq

#: Siegmund's correction of the threshold for the overshoot of a Gaussian random walk
#: (the expected excess over the boundary: 2 x 0.583)
OVERSHOOT = 1.166


def run_length(h: float, drift: float) -> float:
    """Siegmund's average run length [samples] of a one-sided CUSUM with threshold ``h``
    on increments of mean ``drift`` = shift - k and unit variance (the healthy case:
    drift = -k)."""
    b = h + OVERSHOOT
    if abs(drift) < 1e-9:
        return b * b
    m = -drift  # the formula's k
    return (math.exp(2.0 * m * b) - 2.0 * m * b - 1.0) / (2.0 * m * m)


def threshold(mean_samples_between_false_alarms: float, k: float) -> float:
    """The threshold ``h`` of each side of a two-sided CUSUM whose two sides together raise
    a false alarm every ``mean_samples_between_false_alarms`` samples on average."""
    if k <= 0.0:
        raise ValueError(f"the reference value k must be positive, got {k}")
    one_side = 2.0 * mean_samples_between_false_alarms
    if one_side <= run_length(0.0, -k):
        raise ValueError(f"{mean_samples_between_false_alarms:g} samples between false alarms "
                         "is below what a threshold of 0 gives")
    hi = 1.0
    while run_length(hi, -k) < one_side:
        hi *= 2.0
    return float(brentq(lambda h: run_length(h, -k) - one_side, 0.0, hi, xtol=1e-10))


class Cusum:
    """The two-sided CUSUM of one whitened residual."""

    def __init__(self, k: float, h: float) -> None:
        self.k = k
        self.h = h
        self.upper = 0.0
        self.lower = 0.0

    @classmethod
    def designed(cls, shift_sigmas: float, mean_samples_between_false_alarms: float) -> "Cusum":
        """A detector for a shift of ``shift_sigmas`` (k = half of it) with the wanted mean
        run length between false alarms."""
        k = 0.5 * shift_sigmas
        return cls(k, threshold(mean_samples_between_false_alarms, k))

    def delay(self, shift_sigmas: float) -> float:
        """Siegmund's mean detection delay [samples] of a step of ``shift_sigmas``."""
        return run_length(self.h, abs(shift_sigmas) - self.k)

    def update(self, z: float) -> int:
        """One whitened sample: +1 when the upper side alarms, -1 the lower, else 0. A side
        that alarms restarts from 0."""
        self.upper = max(0.0, self.upper + z - self.k)
        self.lower = max(0.0, self.lower - z - self.k)
        if self.upper > self.h:
            self.upper = 0.0
            return 1
        if self.lower > self.h:
            self.lower = 0.0
            return -1
        return 0

    def reset(self) -> None:
        self.upper = self.lower = 0.0
