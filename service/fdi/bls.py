"""Batch least squares over sliding windows with persistence-of-excitation monitoring
(seed eq. 19; docs/fdi.md section B).

Every ``hop`` samples the last ``window`` rows of filtered equation terms are solved:

- (F1) flow balance, one fit per leakage hypothesis h in {I, E1, E2}:
  z_A = theta_q phi_q + c_h phi_h   (internal leakage regressor phi_I = (A1 - A2)(P1 - P2) is
  a combination of the two external ones, which cannot be told apart from it in one fit)
- (F2)+(F3) stacked: z_B - leakage(F1) = theta_beta phi_beta + theta_q phi_q
- (F4) force: z_M = [m, b, F_c, -d_n] phi_M (scaled by nominal values)

R = sum phi phi^T over the window; the estimate is R^-1 sum phi z (eq. 19) and is
**updated only when R / N is well conditioned**: its smallest eigenvalue (columns scaled
by fixed reference magnitudes) must exceed ``pe_min``; otherwise the previous estimate
is held and the window's decision says why.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from service.fdi import regressors as G

HYPOTHESES = ("I", "E1", "E2")

#: Reference magnitudes (RMS on the healthy reference run) of the regressor columns: the
#: information matrix is normalised by them, so lambda_min is a dimensionless excitation
#: level comparable between windows and trajectories.
REF = np.ones(G.N_COLS)
REF[G.C_IA] = 0.1
REF[[G.C_QA, G.C_E1A, G.C_E2A]] = (0.47, 0.15, 0.43)
REF[[G.C_BB1, G.C_QB1, G.C_BB2, G.C_QB2]] = (1.09e4, 1.07e4, 6.4e3, 6.7e3)
REF[[G.C_MM, G.C_BM, G.C_CM, G.C_DM]] = (13.3, 4.9, 50.0, 100.0)
REF_LEAK = {"I": 0.1, "E1": 0.15, "E2": 0.43}


@dataclass(frozen=True, slots=True)
class Fit:
    """One least-squares problem of one window."""

    theta: tuple[float, ...]
    sigma: tuple[float, ...]
    rss: float
    lambda_min: float
    updated: bool
    reason: str


@dataclass(frozen=True, slots=True)
class WindowResult:
    t_s: float
    leak: dict[str, Fit]            # per hypothesis: (theta_q, c_h)
    chambers: Fit                   # (theta_beta, theta_q)
    force: Fit                      # (m, b, F_c, d_n) / nominal
    best_leak: str = "I"
    decisions: dict[str, str] = field(default_factory=dict)


def solve(g: np.ndarray, cols: list[int], w: np.ndarray, n: int, scales: np.ndarray,
          pe_min: float, inflation: float) -> tuple[np.ndarray, np.ndarray, float, float, str]:
    """LS of z = phi theta from the window's Gram matrix G = rows^T rows: phi = the columns
    ``cols``, z = rows @ w. Returns theta, sigma, rss, lambda_min, reason ('' = accepted)."""
    p = len(cols)
    d = scales
    if p == 2:
        return _solve2(g, cols, w, n, scales, pe_min, inflation)
    r = g[np.ix_(cols, cols)] / np.outer(d, d) / n
    lam_min = float(np.linalg.eigvalsh(r)[0])
    if not np.isfinite(lam_min) or lam_min < pe_min:
        return np.zeros(p), np.full(p, np.inf), np.inf, lam_min, (
            f"held: low excitation (lambda_min {lam_min:.3g} < {pe_min:.3g})")
    gw = g @ w
    b = gw[cols] / d / n
    th_n = np.linalg.solve(r, b)
    rss = max(float(w @ gw) - n * float(th_n @ b), 0.0)
    s2 = rss / max(n - p, 1)
    cov = s2 * np.linalg.inv(r) / n * inflation
    return th_n / d, np.sqrt(np.abs(np.diag(cov))) / d, rss, lam_min, ""


def _solve2(g: np.ndarray, cols: list[int], w: np.ndarray, n: int, scales: np.ndarray,
            pe_min: float, inflation: float) -> tuple[np.ndarray, np.ndarray, float, float, str]:
    """The 2-parameter case of :func:`solve` in closed form (no numpy linalg overhead)."""
    i, j = cols
    di, dj = float(scales[0]), float(scales[1])
    gw = g @ w
    return _closed2(float(g[i, i]) / (di * di * n), float(g[i, j]) / (di * dj * n),
                    float(g[j, j]) / (dj * dj * n), float(gw[i]) / (di * n),
                    float(gw[j]) / (dj * n), float(w @ gw), n, 2, di, dj, pe_min, inflation)


def _closed2(a: float, b: float, c: float, b1: float, b2: float, zz: float, n: int, p: int,
             di: float, dj: float, pe_min: float,
             inflation: float) -> tuple[np.ndarray, np.ndarray, float, float, str]:
    """Normal equations [[a, b], [b, c]] th = [b1, b2] (normalised), PE = smallest eigenvalue."""
    half = 0.5 * (a + c)
    lam_min = half - math.sqrt(0.25 * (a - c) ** 2 + b * b)
    det = a * c - b * b
    if not math.isfinite(lam_min) or lam_min < pe_min or det <= 0.0:
        return np.zeros(2), np.full(2, np.inf), np.inf, lam_min, (
            f"held: low excitation (lambda_min {lam_min:.3g} < {pe_min:.3g})")
    t1 = (c * b1 - b * b2) / det
    t2 = (a * b2 - b * b1) / det
    rss = max(zz - n * (t1 * b1 + t2 * b2), 0.0)
    s2 = rss / max(n - p, 1) / n * inflation
    sd1 = math.sqrt(abs(s2 * c / det))
    sd2 = math.sqrt(abs(s2 * a / det))
    return np.array([t1 / di, t2 / dj]), np.array([sd1 / di, sd2 / dj]), rss, lam_min, ""


def _unit(col: int) -> np.ndarray:
    e = np.zeros(G.N_COLS)
    e[col] = 1.0
    return e


class WindowedLeastSquares:
    def __init__(self, window: int, force_window: int, hop: int, pe_min: dict[str, float],
                 inflation: float, geometry: tuple[float, float]) -> None:
        """``pe_min``: the excitation level per fit family ("leak", "chambers", "force")."""
        self.window = window
        self.force_window = max(force_window, window)
        self.hop = hop
        self.pe_min = pe_min
        self.inflation = inflation
        self.geometry = geometry
        self.buf = np.zeros((self.force_window, G.N_COLS))
        self.count = 0
        self.last: WindowResult | None = None
        self._held: dict[str, Fit] = {}
        self._z_a = _unit(G.C_ZA)
        self._z_m = _unit(G.C_ZM)
        self._force_idx = np.array([G.C_ZM, G.C_MM, G.C_BM, G.C_CM, G.C_DM])

    def push(self, row: np.ndarray, t_s: float) -> WindowResult | None:
        """Add one row; a window result when one is due (every ``hop`` rows)."""
        self.buf[self.count % self.force_window] = row
        return self.advance(t_s)

    def restart(self) -> None:
        """Forget the buffered rows (held fits are kept): windows only from new rows."""
        self.count = 0

    def slot(self) -> int:
        """Where the next row goes in :attr:`buf` (a caller may write it there itself and
        then call :meth:`advance`)."""
        return self.count % self.force_window

    def advance(self, t_s: float) -> WindowResult | None:
        """The row at :meth:`slot` is written: count it; a window result when one is due."""
        self.count += 1
        if self.count < self.force_window or self.count % self.hop:
            return None
        k = self.count % self.force_window  # the oldest row (the next to be overwritten)
        if k >= self.window:  # the newest ``window`` rows, as one or two contiguous blocks
            short = self.buf[k - self.window:k]
            g = short.T @ short
        else:
            a, b = self.buf[:k], self.buf[k - self.window:]
            g = a.T @ a + b.T @ b
        bf = self.buf[:, self._force_idx]
        gf = np.zeros((G.N_COLS, G.N_COLS))
        gf[np.ix_(self._force_idx, self._force_idx)] = bf.T @ bf
        res = self._solve(g, self.window, gf, self.force_window, t_s)
        self.last = res
        return res

    def _fit(self, name: str, g: np.ndarray, cols: list[int], w: np.ndarray, n: int,
             scales: np.ndarray) -> Fit:
        family = "leak" if name.startswith("leak") else name
        th, sd, rss, lam, reason = solve(g, cols, w, n, scales, self.pe_min[family],
                                         self.inflation)
        if reason:
            prev = self._held.get(name)
            if prev is None:
                return Fit(tuple(float(x) for x in th), tuple(float(x) for x in sd), rss, lam,
                           False, reason)
            return Fit(prev.theta, prev.sigma, prev.rss, lam, False, reason)
        fit = Fit(tuple(float(x) for x in th), tuple(float(x) for x in sd), rss, lam, True,
                  "updated")
        self._held[name] = fit
        return fit

    def _solve(self, g: np.ndarray, n: int, gf: np.ndarray, nf: int, t_s: float) -> WindowResult:
        leak_col = {"I": G.C_IA, "E1": G.C_E1A, "E2": G.C_E2A}
        leak = {
            h: self._fit(f"leak_{h}", g, [G.C_QA, col], self._z_a, n,
                         np.array([REF[G.C_QA], REF_LEAK[h]]))
            for h, col in leak_col.items()
        }
        best = min(HYPOTHESES, key=lambda h: leak[h].rss)
        c_i = leak["I"].theta[1] if (leak["I"].updated and best == "I") else 0.0
        c_e1 = leak["E1"].theta[1] if best == "E1" else 0.0
        c_e2 = leak["E2"].theta[1] if best == "E2" else 0.0
        # stacked chambers: phi = [BB, QB] of both, z = z_B - leakage of the chosen hypothesis
        w1 = _unit(G.C_ZB1) - c_i * _unit(G.C_DB1) - c_e1 * _unit(G.C_PB1)
        w2 = _unit(G.C_ZB2) - c_i * _unit(G.C_DB2) - c_e2 * _unit(G.C_PB2)
        chambers = self._fit_stacked(g, n, w1, w2)
        force_cols = [G.C_MM, G.C_BM, G.C_CM, G.C_DM]
        force = self._fit("force", gf, force_cols, self._z_m, nf, REF[force_cols])
        decisions = {f"leak_{h}": leak[h].reason for h in HYPOTHESES}
        decisions["chambers"] = chambers.reason
        decisions["force"] = force.reason
        return WindowResult(t_s, leak, chambers, force, best, decisions)

    def _fit_stacked(self, g: np.ndarray, n: int, w1: np.ndarray, w2: np.ndarray) -> Fit:
        """Chambers 1 and 2 stacked: the Gram of the stacked problem is the sum of both."""
        di, dj = float(REF[G.C_BB1]), float(REF[G.C_QB1])
        m = 2 * n
        gw1, gw2 = g @ w1, g @ w2
        th, sd, rss, lam, reason = _closed2(
            float(g[G.C_BB1, G.C_BB1] + g[G.C_BB2, G.C_BB2]) / (di * di * m),
            float(g[G.C_BB1, G.C_QB1] + g[G.C_BB2, G.C_QB2]) / (di * dj * m),
            float(g[G.C_QB1, G.C_QB1] + g[G.C_QB2, G.C_QB2]) / (dj * dj * m),
            float(gw1[G.C_BB1] + gw2[G.C_BB2]) / (di * m),
            float(gw1[G.C_QB1] + gw2[G.C_QB2]) / (dj * m),
            float(w1 @ gw1 + w2 @ gw2), m, 2, di, dj, self.pe_min["chambers"], self.inflation)
        if reason:
            prev = self._held.get("chambers")
            if prev is None:
                return Fit((1.0, 1.0), (math.inf, math.inf), math.inf, lam, False, reason)
            return Fit(prev.theta, prev.sigma, prev.rss, lam, False, reason)
        fit = Fit((float(th[0]), float(th[1])), (float(sd[0]), float(sd[1])), rss, lam, True,
                  "updated")
        self._held["chambers"] = fit
        return fit

