"""The valve gain's standard deviation (docs/fdi.md, "The valve gain's standard
deviation"): first-order propagation of the chambers' fit's covariance to the ratio
theta_q / theta_beta, checked by Monte Carlo, and the healthy windows' scatter learnt as
its lower limit."""

import math
from collections import deque

import numpy as np
import pytest

from service.accommodation.reference_mark import MARK_FIT_PASSES, line_fit
from service.config import ServiceConfig
from service.fdi.bls import HYPOTHESES, Fit, WindowResult
from service.fdi.identification import Identification, ratio_variance
from service.fdi.isolation import drift_from_crossing


@pytest.mark.parametrize(("sd_b", "sd_q", "rho"), [(0.002, 0.002, 0.993), (0.01, 0.02, 0.5),
                                                   (0.005, 0.004, -0.3), (0.003, 0.003, 0.0)])
def test_ratio_variance_matches_monte_carlo(sd_b: float, sd_q: float, rho: float) -> None:
    rng = np.random.default_rng(7)
    theta = (1.05, 0.95)
    cov = rho * sd_b * sd_q
    draws = rng.multivariate_normal(theta, [[sd_b**2, cov], [cov, sd_q**2]], size=400_000)
    empirical = float(np.std(draws[:, 1] / draws[:, 0]))
    predicted = math.sqrt(ratio_variance(theta, (sd_b, sd_q), cov))
    # first order: the relative error is of the order of the relative sds (here <= 2 %),
    # the Monte Carlo's own about 0.1 %
    assert predicted == pytest.approx(empirical, rel=0.03)


def test_strongly_correlated_estimates_give_a_narrow_ratio() -> None:
    """Correlated by 0.993 (the reference sine), the ratio is known far better than either
    estimate; uncorrelated, not."""
    theta, sigma = (1.0, 1.0), (0.002, 0.002)
    narrow = math.sqrt(ratio_variance(theta, sigma, 0.993 * 0.002 * 0.002))
    wide = math.sqrt(ratio_variance(theta, sigma, 0.0))
    assert narrow < 0.15 * 0.002 < 0.002 < wide


def _fit(theta: tuple[float, ...], sigma: tuple[float, ...], covariance: float = math.nan) -> Fit:
    return Fit(theta, sigma, (0.0,) * len(theta), (0.0, 0.0), 1.0, 10.0, True, "updated",
               covariance)


def _window(t_s: float, theta_b: float, q: float) -> WindowResult:
    leak = {h: _fit((1.0, 1e-13 / 1e-12), (0.01, 0.01)) for h in HYPOTHESES}
    chambers = _fit((theta_b, theta_b * q), (1e-4, 1e-4), 0.99e-8)
    return WindowResult(t_s, leak, chambers, _fit((1.0,) * 4, (0.1,) * 4))


def test_flow_gain_sd_is_at_least_the_learnt_healthy_scatter(cfg: ServiceConfig) -> None:
    ident = Identification(cfg.fdi, cfg.model)
    rng = np.random.default_rng(3)
    scatter = 0.004
    for k in range(400):
        ident.on_window(_window(k * cfg.fdi.bls.hop_s, 1.0 + 0.005 * rng.standard_normal(),
                                1.0 + scatter * rng.standard_normal()), suspected=False)
    covariance_sd = math.sqrt(ratio_variance((1.0, 1.0), (1e-4, 1e-4), 0.99e-8))
    assert covariance_sd < 1e-4
    assert ident.est.flow_gain_sd == pytest.approx(scatter, rel=0.25)
    # nothing is learnt while a fault is suspected: a jump of the estimate does not widen it
    before = ident.flow_gain_scatter_var
    for k in range(400, 440):
        ident.on_window(_window(k * cfg.fdi.bls.hop_s, 1.0, 0.7), suspected=True)
    assert ident.flow_gain_scatter_var == before
    assert ident.est.flow_gain_factor == pytest.approx(0.7)


@pytest.mark.parametrize(("rate", "level", "elapsed_s"), [(2e-3, 1.5e-4, 0.8), (-5e-4, -1.5e-4, 2.5),
                                                          (1e-3, 6e-4, 0.3)])
def test_drift_rate_from_the_crossing_is_exact_on_a_first_order_response(
        rate: float, level: float, elapsed_s: float) -> None:
    """docs/fdi.md, "Identification of a drift": the window's estimate of a rate step d is
    dev = d (1 - exp(-s/tau)); counted from its crossing of ``level``, the integral and the
    deviation give d and the offset d s exactly, in closed form and sampled at 1 ms."""
    tau = 1.0
    delta = -tau * math.log(1.0 - level / rate)
    s = delta + elapsed_s
    dev = rate * (1.0 - math.exp(-s / tau))
    integral = rate * (s - delta) - tau * (dev - level)
    got_rate, got_offset = drift_from_crossing(integral, dev, level, elapsed_s, tau)
    assert got_rate == pytest.approx(rate, rel=1e-12)
    assert got_offset == pytest.approx(rate * s, rel=1e-12)
    # sampled: the deviation every 1 ms, the integral from the first sample past the level
    period = 1e-3
    t = np.arange(0.0, s, period)
    devs = rate * (1.0 - np.exp(-t / tau))
    k = int(np.argmax(np.abs(devs) > abs(level)))
    got_rate, got_offset = drift_from_crossing(float(np.sum(devs[k:]) * period), float(devs[-1]),
                                               level, float(t[-1] - t[k]), tau)
    assert got_rate == pytest.approx(rate, rel=5e-3)
    assert got_offset == pytest.approx(rate * t[-1], rel=5e-3)


def test_mark_fixes_line_fit_weights_by_variance() -> None:
    """The reference-mark fixes' straight line (service/accommodation/): exact on a line,
    a fix with a large variance barely moves it, fewer than two fixes give none."""
    fixes: deque[tuple[float, float, float]] = deque(maxlen=MARK_FIT_PASSES)
    assert line_fit(fixes, 0.0) is None
    for k in range(5):
        fixes.append((float(k), 1e-3 + 2e-3 * k, 1e-10))
    value, slope = line_fit(fixes, 5.0)  # type: ignore[misc]
    assert value == pytest.approx(1e-3 + 2e-3 * 5.0) and slope == pytest.approx(2e-3)
    fixes.append((5.0, 0.5, 1e-2))  # an outlier with a huge variance
    value, slope = line_fit(fixes, 5.0)  # type: ignore[misc]
    assert value == pytest.approx(1.1e-2, rel=1e-3) and slope == pytest.approx(2e-3, rel=1e-3)
    assert len(fixes) == MARK_FIT_PASSES
