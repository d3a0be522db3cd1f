"""Sensor-fault checks by analytical redundancy (docs/fdi.md section S).

- stuck: a reading that repeats exactly for ``stuck_samples`` samples while the axis moves
  (with 1 um / 5 kPa noise on 1 um / 1 kPa resolution a live sensor never does);
- position drift: the chamber-equation residuals (F2), (F3) expressed as velocity,
  i.e. the velocity from the position sensor minus the velocity the flows and pressures
  imply (Garimella and Yao's velocity from pressures), averaged over ``window`` samples.
  A drifting position reading biases the first and not the second.
"""

from collections import deque


class StuckCheck:
    def __init__(self, samples: int) -> None:
        self.samples = samples
        self.last: list[float | None] = [None, None, None]
        self.count = [0, 0, 0]

    def step(self, readings: tuple[float, float, float], moving: bool) -> int | None:
        """Index of a stuck channel (0 position, 1 P1, 2 P2) or None."""
        stuck = None
        for i, r in enumerate(readings):
            self.count[i] = self.count[i] + 1 if r == self.last[i] else 0
            self.last[i] = r
            if moving and self.count[i] >= self.samples and stuck is None:
                stuck = i
        return stuck


class DriftCheck:
    """Running mean of the velocity-consistency residual [m/s]."""

    def __init__(self, window: int) -> None:
        self.window = window
        self.values: deque[float] = deque(maxlen=window)
        self.total = 0.0

    def step(self, residual_m_per_s: float) -> float | None:
        if len(self.values) == self.window:
            self.total -= self.values[0]
        self.values.append(residual_m_per_s)
        self.total += residual_m_per_s
        if len(self.values) < self.window:
            return None
        return self.total / self.window

    def reset(self) -> None:
        self.values.clear()
        self.total = 0.0
