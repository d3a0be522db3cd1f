"""The CUSUM at a designed false-alarm rate (service/fdi/cusum.py): Siegmund's run length
against the exact one of the discretised chain (Brook and Evans), and the designed mean
time between false alarms and detection delay against simulated streams."""

import numpy as np
import pytest
from scipy.stats import norm

from service.fdi.cusum import Cusum, run_length, threshold


def exact_run_length(h: float, drift: float, states: int = 1000) -> float:
    """The average run length of a one-sided CUSUM from 0, by the Markov chain on [0, h]
    cut in ``states`` cells (Brook and Evans 1972): (I - P) L = 1."""
    w = h / states
    centres = (np.arange(states) + 0.5) * w
    edges = np.arange(states + 1) * w
    # from state i the next value is max(0, c_i + z + drift), z ~ N(0, 1)
    cdf = norm.cdf(edges[None, :] - centres[:, None] - drift)
    p = np.diff(cdf, axis=1)
    p[:, 0] += cdf[:, 0]  # the mass below 0 lands at 0 (the first cell)
    start = np.zeros(states)
    start[0] = 1.0
    lengths = np.linalg.solve(np.eye(states) - p, np.ones(states))
    # from exactly 0: one step to the chain's distribution after it
    first = np.diff(norm.cdf(edges - drift))
    first[0] += norm.cdf(-drift)
    return float(1.0 + first @ lengths)


@pytest.mark.parametrize(("h", "k"), [(3.0, 0.5), (5.0, 0.5), (4.0, 1.0), (8.0, 0.25)])
def test_siegmund_run_length_against_the_exact_chain(h: float, k: float) -> None:
    """Siegmund's formula keeps the overshoot's correction fixed: 1 % off at k = 0.5, 6 % at
    k = 1 (the chain with 1000 cells is within 0.3 % of its limit)."""
    healthy, shifted = run_length(h, -k), run_length(h, 2.0 * k - k)
    assert healthy == pytest.approx(exact_run_length(h, -k), rel=0.08)
    assert shifted == pytest.approx(exact_run_length(h, k), rel=0.1)


def test_threshold_inverts_the_run_length() -> None:
    for samples in (100.0, 1e4, 1e6):
        for k in (0.25, 0.5, 1.0):
            h = threshold(samples, k)
            assert run_length(h, -k) == pytest.approx(2.0 * samples, rel=1e-9)
    with pytest.raises(ValueError):
        threshold(1.0, 0.5)
    with pytest.raises(ValueError):
        threshold(1e4, 0.0)


def _run_lengths(detector: Cusum, shift: float, chains: int, seed: int) -> np.ndarray:
    """Samples to the first alarm of ``chains`` independent copies of ``detector`` on
    N(shift, 1) streams (vectorised; the scalar update is checked against it below)."""
    rng = np.random.default_rng(seed)
    up, lo = np.zeros(chains), np.zeros(chains)
    first = np.zeros(chains)
    alive = np.ones(chains, dtype=bool)
    n = 0
    while alive.any():
        n += 1
        z = rng.standard_normal(chains) + shift
        up = np.maximum(0.0, up + z - detector.k)
        lo = np.maximum(0.0, lo - z - detector.k)
        hit = alive & ((up > detector.h) | (lo > detector.h))
        first[hit] = n
        alive &= ~hit
    return first


def test_measured_mean_time_between_false_alarms_is_the_designed_one() -> None:
    designed = 2000.0
    detector = Cusum.designed(1.0, designed)
    lengths = _run_lengths(detector, 0.0, 4000, seed=11)
    # the run length is close to exponential: the mean of 4000 is within +-3.2 % (2 SE)
    assert lengths.mean() == pytest.approx(designed, rel=0.1)


def test_detection_delay_is_the_designed_one() -> None:
    detector = Cusum.designed(2.0, 1e5)
    lengths = _run_lengths(detector, 2.0, 4000, seed=12)
    assert lengths.mean() == pytest.approx(detector.delay(2.0), rel=0.1)


def test_scalar_update_alarms_on_each_side_and_restarts() -> None:
    detector = Cusum(0.5, 4.0)
    rng = np.random.default_rng(3)
    up, lo = 0.0, 0.0
    for z in rng.standard_normal(5000) * 2.0:
        up, lo = max(0.0, up + z - 0.5), max(0.0, lo - z - 0.5)
        expected = 1 if up > 4.0 else (-1 if lo > 4.0 else 0)
        if expected == 1:
            up = 0.0
        elif expected == -1:
            lo = 0.0
        assert detector.update(float(z)) == expected
    detector.reset()
    assert detector.upper == detector.lower == 0.0
