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
    """Running mean of the velocity-consistency residual [m/s] over ``window`` samples,
    tested against its own healthy baseline.

    The model's flows are never exact: at the corners of the uncertainty set the residual
    has a mean of up to about 2 mm/s with no drift at all (measured: m = 30 kg, beta_e =
    2.8e8 Pa, k_q + 10 %, b = 20). That part is stationary; a drift starts at its onset. So
    the check reports the window mean minus a slow baseline learnt while no fault is
    suspected (cumulative mean, then exponential with ``baseline_samples``), and nothing
    until ``min_baseline`` samples of baseline exist (docs/fdi.md section S).
    """

    def __init__(self, window: int, baseline_samples: int, min_baseline: int,
                 rate_window: int) -> None:
        self.window = window
        self.values: deque[float] = deque(maxlen=window)
        self.total = 0.0
        self.rate_window = min(rate_window, window)
        self.newest: deque[float] = deque(maxlen=self.rate_window)
        self.recent = 0.0  # sum of the newest rate_window values
        self.baseline_samples = baseline_samples
        self.min_baseline = min_baseline
        self.baseline = 0.0
        self.learnt = 0
        self.mean: float | None = None

    def step(self, residual_m_per_s: float) -> float | None:
        """The window mean's deviation from the baseline, or None while not armed."""
        if len(self.values) == self.window:
            self.total -= self.values[0]
        if len(self.newest) == self.rate_window:
            self.recent -= self.newest[0]
        self.values.append(residual_m_per_s)
        self.newest.append(residual_m_per_s)
        self.total += residual_m_per_s
        self.recent += residual_m_per_s
        if len(self.values) < self.window:
            self.mean = None
            return None
        self.mean = self.total / self.window
        if self.learnt < self.min_baseline:
            return None
        return self.mean - self.baseline

    def rate(self) -> float | None:
        """Deviation of the newest ``rate_window`` samples' mean from the baseline: the drift
        rate once its onset is at least that long ago [m/s]."""
        if len(self.newest) < self.rate_window or self.learnt < self.min_baseline:
            return None
        return self.recent / self.rate_window - self.baseline

    def integral(self) -> float | None:
        """Sum of the deviations over the window [m/s x samples]: times the period, the
        offset a drift that began inside the window has built up."""
        if self.mean is None or self.learnt < self.min_baseline:
            return None
        return (self.mean - self.baseline) * self.window

    def learn(self) -> None:
        """Fold the current window mean into the baseline (call when no fault is suspected)."""
        if self.mean is None:
            return
        self.learnt += 1
        a = max(1.0 / self.learnt, 1.0 / self.baseline_samples)
        self.baseline += a * (self.mean - self.baseline)

    def reset(self) -> None:
        """Restart the window (the baseline, learnt on the healthy axis, is kept)."""
        self.values.clear()
        self.newest.clear()
        self.total = 0.0
        self.recent = 0.0
        self.mean = None
