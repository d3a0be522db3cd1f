"""The whole-log least-squares problems of the identification (service/commissioning/identify.py):
the equations stacked from the batch-LS detector's regressor columns (F1 flow balance,
F2+F3 chambers, F4 force; docs/commissioning.md), their solution over a Gram matrix, the
estimates' worst-case bias bounds, a ratio's first-order spread."""

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from service.fdi import regressors


@dataclass(frozen=True, slots=True)
class Solved:
    """One stacked least-squares problem solved over the whole log."""

    theta: np.ndarray
    covariance: np.ndarray
    rss: float
    #: the share of the equations' left side (sum of squares) the fit explains
    explained: float
    rows: int
    #: smallest eigenvalue of the Gram normalised to unit diagonal: 1 for orthogonal
    #: regressors, 0 for regressors one of which is a combination of the others
    separation: float


#: an equation: its z column and the column each parameter multiplies (-1: not in it)
Equation = tuple[int, tuple[int, ...]]


def solve(gram: np.ndarray, equations: Sequence[Equation], n: int,
          inflation: float) -> Solved:
    """theta minimising sum over the equations of |z - phi theta|^2, every equation one row
    per sample: ``equations`` = (z column, the column each parameter multiplies, -1 where it
    does not appear in that equation). ``gram``: rows^T rows of the samples (n of them)."""
    p = len(equations[0][1])
    g = np.zeros((p, p))
    b = np.zeros(p)
    zz = 0.0
    for z, cols in equations:
        for i, ci in enumerate(cols):
            if ci < 0:
                continue
            b[i] += gram[ci, z]
            for j, cj in enumerate(cols):
                if cj >= 0:
                    g[i, j] += gram[ci, cj]
        zz += gram[z, z]
    d = np.sqrt(np.maximum(np.diag(g), 1e-300))
    gn = g / np.outer(d, d)
    separation = float(np.linalg.eigvalsh(gn)[0])
    theta = np.linalg.solve(gn, b / d) / d
    rss = max(zz - float(theta @ b), 0.0)
    rows = n * len(equations)
    s2 = rss / max(rows - p, 1) * inflation
    cov = s2 * np.linalg.inv(gn) / np.outer(d, d)
    return Solved(theta, cov, rss, 1.0 - rss / zz if zz > 0 else 0.0, rows, separation)


#: the chamber fit (F2 and F3 stacked, docs/commissioning.md): bulk modulus, each land's
#: flow gain and, as nuisance terms, the leakage columns of both chambers (the column each
#: parameter multiplies in chamber 1's and chamber 2's equation; -1: not in it)
CHAMBER_EQUATIONS: list[Equation] = [
    (regressors.C_ZB1, (regressors.C_BB1, regressors.C_QB1, -1, regressors.C_DB1,
                        regressors.C_PB1, -1)),
    (regressors.C_ZB2, (regressors.C_BB2, -1, regressors.C_QB2, regressors.C_DB2, -1,
                        regressors.C_PB2)),
]
#: the force fit (F4): mass, viscous, Coulomb, lumped force, each relative to its column's
#: nominal scale (service/fdi/regressors.py)
FORCE_EQUATION: Equation = (regressors.C_ZM, (regressors.C_MM, regressors.C_BM, regressors.C_CM,
                                    regressors.C_DM))
#: the flow balance (F1) with the detector's internal-leakage hypothesis: its fit quality
#: is reported (F1 is A2 F2 + A1 F3, so it adds no parameter)
FLOW_EQUATION: Equation = (regressors.C_ZA, (regressors.C_QA, regressors.C_IA))
#: the equations of :attr:`Identified.fits`, by name
EQUATIONS: dict[str, list[Equation]] = {"F1 flow balance": [FLOW_EQUATION],
                                        "F2+F3 chambers": CHAMBER_EQUATIONS,
                                        "F4 force": [FORCE_EQUATION]}


def bias_bounds(fit: Solved, equations: Sequence[Equation],
                rows: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """The most the fit's estimates could be moved by an unmodelled term of the size of its
    residual: theta = G^-1 Phi^T (z + e), so |d theta_i| <= max|e| sum_k |(Phi G^-1)_ki|;
    with max|e| taken as the residual's RMS (docs/commissioning.md, "Bias bounds"). A worst
    case, every row's error aligned against the estimate: far wider than the estimate's sd,
    and meant to be. It decides whether a log pins a parameter at all."""
    p = len(equations[0][1])
    g = np.zeros((p, p))
    phis = []
    for _, r in rows:
        for _, cols in equations:
            phi = np.zeros((len(r), p))
            for i, c in enumerate(cols):
                if c >= 0:
                    phi[:, i] = r[:, c]
            g += phi.T @ phi
            phis.append(phi)
    g_inv = np.linalg.inv(g)
    total = sum(np.abs(phi @ g_inv).sum(axis=0) for phi in phis)
    bound: np.ndarray = math.sqrt(fit.rss / max(fit.rows, 1)) * np.asarray(total)
    return bound


def ratio(num: float, den: float, var_n: float, var_d: float, cov: float) -> tuple[float, float]:
    """num / den and its standard deviation (first order)."""
    r = num / den
    var = (var_n - 2.0 * r * cov + r * r * var_d) / (den * den)
    return r, math.sqrt(max(var, 0.0))
