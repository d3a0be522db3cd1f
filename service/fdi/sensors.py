"""Sensor-fault checks by analytical redundancy (docs/fdi.md section S).

- stuck: a reading that repeats exactly for ``stuck_samples`` samples while the axis moves
  (with 1 um / 5 kPa noise on 1 um / 1 kPa resolution a live sensor never does);
- position drift: the chamber-equation residuals (F2), (F3) expressed as velocity,
  i.e. the velocity from the position sensor minus the velocity the flows and pressures
  imply (Garimella and Yao's velocity from pressures), averaged over ``window`` samples.
  A drifting position reading biases the first and not the second.
"""

import math

import numpy as np
from numba import njit  # explicit signatures: compiled (or loaded from cache) at import


class StuckCheck:
    def __init__(self, samples: int) -> None:
        self.samples = samples
        # per channel (position, P1, P2): the last reading and how often it repeated
        self.last = np.full(3, math.nan)
        self.count = np.zeros(3)

    def step(self, readings: tuple[float, float, float], moving: bool) -> int | None:
        """Index of a stuck channel (0 position, 1 P1, 2 P2) or None."""
        i = _stuck_step(self.last, self.count, readings[0], readings[1], readings[2], moving,
                        self.samples)
        return None if i < 0 else i


@njit("i8(f8[::1], f8[::1], f8, f8, f8, b1, i8)", cache=True)
def _stuck_step(last: np.ndarray, count: np.ndarray, x: float, p1: float, p2: float,
                moving: bool, samples: int) -> int:
    stuck = -1
    for i, r in ((0, x), (1, p1), (2, p2)):
        count[i] = count[i] + 1.0 if r == last[i] else 0.0
        last[i] = r
        if moving and count[i] >= samples and stuck < 0:
            stuck = i
    return stuck


# DriftCheck state fields
_TOTAL, _RECENT, _COUNT, _POS, _BASE, _LEARNT, _MEAN, _VAR = range(8)


class DriftCheck:
    """Running mean of the velocity-consistency residual [m/s] over ``window`` samples,
    tested against its own healthy baseline.

    The model's flows are never exact: at the corners of the uncertainty set the residual
    has a mean of up to about 2 mm/s with no drift at all (measured: m = 30 kg, beta_e =
    2.8e8 Pa, k_q + 10 %, b = 20). That part is stationary; a drift starts at its onset. So
    the check reports the window mean minus a slow baseline learnt while no fault is
    suspected (cumulative mean, then exponential with ``baseline_samples``), and nothing
    until ``min_baseline`` samples of baseline exist (docs/fdi.md section S).

    The window is a ring buffer; the newest ``rate_window`` of its values give the rate.
    """

    def __init__(self, window: int, baseline_samples: int, min_baseline: int,
                 rate_window: int) -> None:
        self.window = window
        self.ring = np.zeros(window)
        self.state = np.zeros(8)
        self.state[_MEAN] = math.nan
        self.rate_window = min(rate_window, window)
        self.baseline_samples = baseline_samples
        self.min_baseline = min_baseline

    @property
    def baseline(self) -> float:
        return float(self.state[_BASE])

    @property
    def learnt(self) -> int:
        return int(self.state[_LEARNT])

    @property
    def spread(self) -> float:
        """The healthy scatter (RMS) of the window mean about the baseline [m/s], learnt
        with it."""
        return math.sqrt(max(float(self.state[_VAR]), 0.0))

    @property
    def mean(self) -> float | None:
        m = float(self.state[_MEAN])
        return None if math.isnan(m) else m

    def step(self, residual_m_per_s: float) -> float | None:
        """The window mean's deviation from the baseline, or None while not armed."""
        d = _drift_step(self.state, self.ring, residual_m_per_s, self.rate_window,
                        self.min_baseline)
        return None if math.isnan(d) else d

    def rate(self) -> float | None:
        """Deviation of the newest ``rate_window`` samples' mean from the baseline: the drift
        rate once its onset is at least that long ago [m/s]."""
        s = self.state
        if s[_COUNT] < self.rate_window or s[_LEARNT] < self.min_baseline:
            return None
        return float(s[_RECENT] / self.rate_window - s[_BASE])

    def integral(self) -> float | None:
        """Sum of the deviations over the window [m/s x samples]: times the period, the
        offset a drift that began inside the window has built up."""
        s = self.state
        if math.isnan(s[_MEAN]) or s[_LEARNT] < self.min_baseline:
            return None
        return float((s[_MEAN] - s[_BASE]) * self.window)

    def learn(self) -> None:
        """Fold the current window mean into the baseline (call when no fault is suspected)."""
        _drift_learn(self.state, self.baseline_samples)

    def reset(self) -> None:
        """Restart the window (the baseline, learnt on the healthy axis, is kept)."""
        s = self.state
        s[_TOTAL] = s[_RECENT] = s[_COUNT] = s[_POS] = 0.0
        s[_MEAN] = math.nan


@njit("f8(f8[::1], f8[::1], f8, i8, i8)", cache=True)
def _drift_step(s: np.ndarray, ring: np.ndarray, value: float, rate_window: int,
                min_baseline: int) -> float:
    """One value into the window; the mean's deviation from the baseline, NaN if not armed."""
    window = ring.shape[0]
    count, pos = int(s[_COUNT]), int(s[_POS])
    if count == window:  # the oldest value (at pos) leaves the window
        s[_TOTAL] -= ring[pos]
    if count >= rate_window:  # ... and the value rate_window ago leaves the newest part
        s[_RECENT] -= ring[(pos - rate_window) % window]
    ring[pos] = value
    s[_POS] = (pos + 1) % window
    s[_COUNT] = min(count + 1, window)
    s[_TOTAL] += value
    s[_RECENT] += value
    if s[_COUNT] < window:
        s[_MEAN] = math.nan
        return math.nan
    s[_MEAN] = s[_TOTAL] / window
    if s[_LEARNT] < min_baseline:
        return math.nan
    return float(s[_MEAN] - s[_BASE])


@njit("void(f8[::1], i8)", cache=True)
def _drift_learn(s: np.ndarray, baseline_samples: int) -> None:
    if math.isnan(s[_MEAN]):
        return
    s[_LEARNT] += 1.0
    a = max(1.0 / s[_LEARNT], 1.0 / baseline_samples)
    d = s[_MEAN] - s[_BASE]
    if s[_LEARNT] > 1.0:  # the healthy scatter of the window mean about the baseline
        s[_VAR] += a * (d * d - s[_VAR])
    s[_BASE] += a * d


@njit("UniTuple(f8, 2)(f8[::1], f8, f8, f8, f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], i8, i8)", cache=True)
def drift_pair_step(row: np.ndarray, th_b: float, th_q: float, c_i: float, k: np.ndarray,
                    s1: np.ndarray, ring1: np.ndarray, s2: np.ndarray, ring2: np.ndarray,
                    rate_window: int, min_baseline: int) -> tuple[float, float]:
    """Both chambers' velocity-consistency residuals of one regressor row (F2, F3 with the
    slow estimates theta_beta, theta_q, c_I) into their windows; their deviations (NaN: not
    armed). ``k`` = (C_ZB1, C_BB1, C_QB1, C_DB1, C_ZB2, C_BB2, C_QB2, C_DB2 column indices,
    beta_n A1, beta_n A2)."""
    z1, b1, q1, d1 = int(k[0]), int(k[1]), int(k[2]), int(k[3])
    z2, b2, q2, d2 = int(k[4]), int(k[5]), int(k[6]), int(k[7])
    model1 = th_b * row[b1] + th_q * row[q1] + c_i * row[d1]
    model2 = th_b * row[b2] + th_q * row[q2] + c_i * row[d2]
    r1 = (row[z1] - model1) / (th_b * k[8])
    r2 = -(row[z2] - model2) / (th_b * k[9])
    return (_drift_step(s1, ring1, r1, rate_window, min_baseline),
            _drift_step(s2, ring2, r2, rate_window, min_baseline))
