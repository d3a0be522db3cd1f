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

from dataclasses import dataclass, field

import numpy as np

from service.fdi import regressors as G

HYPOTHESES = ("I", "E1", "E2")

#: Reference magnitudes (RMS on the healthy reference run) of the regressor columns: the
#: information matrix is normalised by them, so lambda_min is a dimensionless excitation
#: level comparable between windows and trajectories.
REF = np.ones(G.N_COLS)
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


def solve(z: np.ndarray, phi: np.ndarray, scales: np.ndarray, pe_min: float,
          inflation: float) -> tuple[np.ndarray, np.ndarray, float, float, str]:
    """LS of z = phi theta with PE check. Returns theta, sigma, rss, lambda_min, reason ('' = ok)."""
    n, p = phi.shape
    phin = phi / scales
    r = phin.T @ phin / n
    lam_min = float(np.linalg.eigvalsh(r)[0])
    if not np.isfinite(lam_min) or lam_min < pe_min:
        return np.zeros(p), np.full(p, np.inf), np.inf, lam_min, (
            f"held: low excitation (lambda_min {lam_min:.3g} < {pe_min:.3g})")
    b = phin.T @ z / n
    th_n = np.linalg.solve(r, b)
    res = z - phin @ th_n
    rss = float(res @ res)
    s2 = rss / max(n - p, 1)
    cov = s2 * np.linalg.inv(r) / n * inflation
    return th_n / scales, np.sqrt(np.diag(cov)) / scales, rss, lam_min, ""


class WindowedLeastSquares:
    def __init__(self, window: int, force_window: int, hop: int, pe_min: float,
                 inflation: float, geometry: tuple[float, float]) -> None:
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

    def push(self, row: np.ndarray, t_s: float) -> WindowResult | None:
        self.buf[self.count % self.force_window] = row
        self.count += 1
        if self.count < self.force_window or self.count % self.hop:
            return None
        # oldest-first view of the ring buffer
        k = self.count % self.force_window
        full = np.concatenate([self.buf[k:], self.buf[:k]]) if k else self.buf
        res = self._solve(full[-self.window:], full, t_s)
        self.last = res
        return res

    def _fit(self, name: str, z: np.ndarray, phi: np.ndarray, scales: np.ndarray) -> Fit:
        th, sd, rss, lam, reason = solve(z, phi, scales, self.pe_min, self.inflation)
        if reason:
            prev = self._held.get(name)
            if prev is None:
                return Fit(tuple(th), tuple(sd), rss, lam, False, reason)
            return Fit(prev.theta, prev.sigma, prev.rss, lam, False, reason)
        fit = Fit(tuple(float(x) for x in th), tuple(float(x) for x in sd), rss, lam, True,
                  "updated")
        self._held[name] = fit
        return fit

    def _solve(self, w: np.ndarray, wf: np.ndarray, t_s: float) -> WindowResult:
        a1, a2 = self.geometry
        z_a = w[:, G.C_ZA]
        phi_i = (a1 - a2) * (-w[:, G.C_E1A] / a2 + w[:, G.C_E2A] / a1)
        leak_cols = {"I": phi_i, "E1": w[:, G.C_E1A], "E2": w[:, G.C_E2A]}
        leak = {
            h: self._fit(f"leak_{h}", z_a, np.column_stack([w[:, G.C_QA], col]),
                         np.array([REF[G.C_QA], REF_LEAK[h]]))
            for h, col in leak_cols.items()
        }
        best = min(HYPOTHESES, key=lambda h: leak[h].rss)
        c_i = leak["I"].theta[1] if leak["I"].updated else 0.0
        c_e1 = leak["E1"].theta[1] if best == "E1" else 0.0
        c_e2 = leak["E2"].theta[1] if best == "E2" else 0.0
        if best != "I":
            c_i = 0.0
        z_b = np.concatenate([
            w[:, G.C_ZB1] - c_i * w[:, G.C_DB1] - c_e1 * w[:, G.C_PB1],
            w[:, G.C_ZB2] - c_i * w[:, G.C_DB2] - c_e2 * w[:, G.C_PB2],
        ])
        phi_b = np.column_stack([
            np.concatenate([w[:, G.C_BB1], w[:, G.C_BB2]]),
            np.concatenate([w[:, G.C_QB1], w[:, G.C_QB2]]),
        ])
        chambers = self._fit("chambers", z_b, phi_b, np.array([REF[G.C_BB1], REF[G.C_QB1]]))
        force_cols = [G.C_MM, G.C_BM, G.C_CM, G.C_DM]
        force = self._fit("force", wf[:, G.C_ZM], wf[:, force_cols], REF[force_cols])
        decisions = {f"leak_{h}": leak[h].reason for h in HYPOTHESES}
        decisions["chambers"] = chambers.reason
        decisions["force"] = force.reason
        return WindowResult(t_s, leak, chambers, force, best, decisions)
