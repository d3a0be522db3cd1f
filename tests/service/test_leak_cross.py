"""The one-path leakage fits' responses to the other paths (service/fdi/bls.py, Fit.cross):
a window whose flow balance holds healthy leakages of the two other paths moves the
hypothesis' coefficient by exactly sum_j M_hj c_j, and the isolation's healthy maximum is
built from them (docs/fdi.md, "Healthy leakages together")."""

import numpy as np
import pytest

from service.fdi import bls, regressors
from service.fdi.identification import Estimates
from service.fdi.isolation import ComponentIsolation


def _window(c_e1: float, c_e2: float) -> bls.WindowResult:
    rng = np.random.default_rng(3)
    n = 300
    c = regressors
    t = np.arange(n) * 1e-3
    rows = np.zeros((n, c.N_COLS))
    xv = 0.4 * np.sin(2 * np.pi * 2.0 * t) + 0.05 * rng.standard_normal(n)
    rows[:, c.C_QA] = bls.REF[c.C_QA] * xv
    p1 = 1.0 + 0.4 * np.cos(2 * np.pi * 0.9 * t)
    p2 = 1.0 + 0.2 * np.sin(2 * np.pi * 1.7 * t)
    rows[:, c.C_E1A] = bls.REF[c.C_E1A] * p1
    rows[:, c.C_E2A] = bls.REF[c.C_E2A] * p2
    a1, a2 = 4.91e-4, 2.9e-4
    rows[:, c.C_IA] = (a1 - a2) * (-rows[:, c.C_E1A] / a2 + rows[:, c.C_E2A] / a1)
    rows[:, c.C_ZA] = 0.98 * rows[:, c.C_QA] + c_e1 * rows[:, c.C_E1A] + c_e2 * rows[:, c.C_E2A]
    w = bls.WindowedLeastSquares(n, n, 50, {"leak": 0.0, "chambers": 0.0, "force": 1e300}, 1.0,
                                 (a1, a2))
    res = None
    for k in range(n):
        res = w.push(rows[k], k * 1e-3) or res
    assert res is not None
    return res


def test_the_internal_fit_reads_the_external_leakages_through_its_responses() -> None:
    base = _window(0.0, 0.0)
    both = _window(0.2, 0.3)
    fit = both.leak["I"]
    m_e1, m_e2 = fit.cross
    assert m_e1 != 0.0 and m_e2 != 0.0
    moved = fit.theta[1] - base.leak["I"].theta[1]
    assert moved == pytest.approx(m_e1 * 0.2 + m_e2 * 0.3, rel=1e-6)
    # the E1 fit: its own leakage at 1, the E2 leakage through its response
    e1 = both.leak["E1"]
    assert e1.theta[1] - base.leak["E1"].theta[1] == pytest.approx(0.2 + e1.cross[1] * 0.3,
                                                                    rel=1e-6)


def test_healthy_fit_maximum_adds_the_other_paths_through_positive_responses() -> None:
    e = Estimates(2e8, 1e6, 1.0, 0.01)
    e.leak_cross = {"I": {"E1": 2.0, "E2": -0.5}}
    limits = {"I": 5e-13, "E1": 2e-13, "E2": 2e-13}
    assert ComponentIsolation.healthy_fit_max(e, "I", limits) == pytest.approx(9e-13)
    assert ComponentIsolation.healthy_fit_max(e, "E2", limits) == 2e-13  # no responses yet
