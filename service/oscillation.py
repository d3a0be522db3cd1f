"""Run-time detection of a sustained oscillation of the loop (docs/controller.md,
"Oscillation at run time").

The valve command's content above ``cutoff_hz`` (a first-order high-pass) is averaged in
mean square over ``tau_s``; an RMS above ``threshold`` is an oscillation of the loop, not a
plant fault. A tracking loop on this axis puts a few per cent of the full command above
10 Hz (the noise the observer passes, the friction reversals); a limit cycle of the
pressure loop swings the command over most of its range. Pure: fed one command per
sample.
"""

import math

import numpy as np

from service.config import OscillationConfig


class OscillationWatch:
    """High-passed command, mean square, threshold."""

    def __init__(self, cfg: OscillationConfig, period_s: float) -> None:
        self.cfg = cfg
        self._a = 1.0 / (1.0 + 2.0 * math.pi * cfg.cutoff_hz * period_s)
        self._w = period_s / cfg.tau_s
        self._last_u = 0.0
        self._y = 0.0
        self.mean_square = 0.0
        #: the service time of the first detection (None: none)
        self.detected_s: float | None = None

    @property
    def rms(self) -> float:
        return math.sqrt(self.mean_square)

    def update(self, t_s: float, command: float, periods: int = 1) -> bool:
        """One command; True at the sample where an oscillation is first detected."""
        y = self._a * (self._y + command - self._last_u)
        self._y, self._last_u = y, command
        self.mean_square += (y * y - self.mean_square) * min(1.0, self._w * periods)
        if self.detected_s is None and self.mean_square > self.cfg.threshold ** 2:
            self.detected_s = t_s
            return True
        return False


class EstimateSnapshots:
    """The ARC's estimates one and two seconds back (taken every second), for the
    oscillation reaction's roll-back."""

    def __init__(self, nominal: np.ndarray) -> None:
        self.older, self.newer = nominal, nominal
        self.due_s = 1.0

    def due(self, t_s: float) -> bool:
        return t_s >= self.due_s

    def take(self, t_s: float, estimates: np.ndarray) -> None:
        self.older, self.newer = self.newer, estimates
        self.due_s = t_s + 1.0
