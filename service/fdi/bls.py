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

Bias bound. An error e in the equation (z = Phi theta + e) moves the estimate by
R^-1 Phi^T e. The supply pressure's error is e = dPs S + D (Q S) with the rows' supply
sensitivity columns S and Q S (service/fdi/regressors.py), an offset |dPs| <= dPs_max and a
droop 0 <= D <= D_max: so each estimate of the flow equations is off by at most
|(R^-1 Phi^T S)_i| dPs_max + |(R^-1 Phi^T Q S)_i| D_max, which every fit reports beside its
standard deviation (:attr:`Fit.bias`; docs/fdi.md, "Supply pressure").

Healthy leakages of the other paths. By the same linearity a leakage c_j of path j (in
z_A as c_j phi_j) moves the one-path fit of hypothesis h by M_hj c_j, M_hj the h
coefficient of the fit of phi_j itself: each leakage fit reports its M_hj
(:attr:`Fit.cross`), from which the isolation bounds what healthy leakages of all three
paths at once can make the fit read (docs/fdi.md, "Healthy leakages together").
"""

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit  # explicit signature: compiled (or loaded from cache) at import

from service.fdi import regressors
from service.fdi.regressors import (
    C_BB1,
    C_BB2,
    C_BM,
    C_CM,
    C_D1,
    C_D2,
    C_DA,
    C_DB1,
    C_DB2,
    C_DM,
    C_E1A,
    C_E2A,
    C_IA,
    C_MM,
    C_PB1,
    C_PB2,
    C_QA,
    C_QB1,
    C_QB2,
    C_S1,
    C_S2,
    C_SA,
    C_ZA,
    C_ZB1,
    C_ZB2,
    C_ZM,
)

HYPOTHESES = ("I", "E1", "E2")

#: Reference magnitudes (RMS on the healthy reference run) of the regressor columns: the
#: information matrix is normalised by them, so lambda_min is a dimensionless excitation
#: level comparable between windows and trajectories.
REF = np.ones(regressors.N_COLS)
REF[C_IA] = 0.1
REF[[C_QA, C_E1A, C_E2A]] = (0.47, 0.15, 0.43)
REF[[C_BB1, C_QB1, C_BB2, C_QB2]] = (1.09e4, 1.07e4, 6.4e3, 6.7e3)
REF[[C_MM, C_BM, C_CM, C_DM]] = (13.3, 4.9, 50.0, 100.0)


@dataclass(frozen=True, slots=True)
class Fit:
    """One least-squares problem of one window."""

    theta: tuple[float, ...]
    sigma: tuple[float, ...]
    bias: tuple[float, ...]
    """Largest bias of each estimate from the supply pressure's error (module doc)."""
    cross: tuple[float, ...]
    """A leakage fit's coefficient per unit leakage of each other path (the other two
    hypotheses in HYPOTHESES order; empty for the other fits; module doc)."""
    rss: float
    lambda_min: float
    updated: bool
    reason: str
    covariance: float = math.nan
    """The covariance of a two-parameter fit's two estimates, with sigma's inflation (NaN
    for the force fit)."""


@dataclass(frozen=True, slots=True)
class WindowResult:
    t_s: float
    leak: dict[str, Fit]            # per hypothesis: (theta_q, c_h)
    chambers: Fit                   # (theta_beta, theta_q)
    force: Fit                      # (m, b, F_c, d_n) / nominal
    best_leak: str = "I"
    decisions: dict[str, str] = field(default_factory=dict)


#: The fits of one window, in the order of :func:`_window`'s output rows.
FITS = ("leak_I", "leak_E1", "leak_E2", "chambers", "force")
_LEAK_COL = (C_IA, C_E1A, C_E2A)
#: Output row of one fit: theta[0:4], sigma[4:8], rss, lambda_min, state (updated, held
#: with a previous estimate, held without one), bias[11:15].
_RSS, _LAM, _STATE, _BIAS, _ROW = 8, 9, 10, 11, 15
#: a two-parameter fit's covariance of its two estimates, in the sigma row's free slot
_COV = 6
#: a leakage fit's responses to the other two paths' leakages, in the bias row's free slots
_CROSS = _BIAS + 2
UPDATED, HELD, HELD_NONE = 1.0, 0.0, -1.0
_FORCE_COLS = (C_MM, C_BM, C_CM, C_DM)
_FORCE_IDX = (C_ZM, *_FORCE_COLS)   # the columns of the force window's Gram, in order


@njit(cache=True)
def _closed2(a: float, b: float, c: float, b1: float, b2: float, zz: float, n: int,
             di: float, dj: float, pe_min: float, inflation: float, sens: np.ndarray,
             res: np.ndarray) -> bool:
    """Normal equations [[a, b], [b, c]] th = [b1, b2] (normalised by the column scales di,
    dj and n), PE = their smallest eigenvalue. Writes lambda_min, and theta, sigma, rss and
    the bias bounds when accepted; returns whether it was. ``sens`` = (offset sensitivity
    of both normal equations, droop's, normalised like b1, b2; the offset's and the droop's
    largest size)."""
    half = 0.5 * (a + c)
    lam = half - math.sqrt(0.25 * (a - c) * (a - c) + b * b)
    det = a * c - b * b
    res[_LAM] = lam
    if not math.isfinite(lam) or lam < pe_min or det <= 0.0:
        return False
    t1 = (c * b1 - b * b2) / det
    t2 = (a * b2 - b * b1) / det
    rss = max(zz - n * (t1 * b1 + t2 * b2), 0.0)
    s2 = rss / max(n - 2, 1) / n * inflation
    res[0], res[1] = t1 / di, t2 / dj
    res[4], res[5] = math.sqrt(abs(s2 * c / det)) / di, math.sqrt(abs(s2 * a / det)) / dj
    res[_COV] = -s2 * b / det / (di * dj)
    res[_RSS] = rss
    so1, so2, sd1, sd2, off, droop = sens[0], sens[1], sens[2], sens[3], sens[4], sens[5]
    res[_BIAS] = (abs(c * so1 - b * so2) * off + abs(c * sd1 - b * sd2) * droop) / det / di
    res[_BIAS + 1] = (abs(a * so2 - b * so1) * off + abs(a * sd2 - b * sd1) * droop) / det / dj
    return True


@njit(cache=True)
def _force(gf: np.ndarray, n: int, d: np.ndarray, pe_min: float, inflation: float,
           res: np.ndarray) -> bool:
    """z_M = phi_M theta from the force Gram ``gf`` (columns :data:`_FORCE_IDX`: z first),
    columns scaled by ``d``: R = Gram / (d d^T) / n, accepted when its smallest eigenvalue
    reaches ``pe_min``; theta = R^-1 b / d, cov = s^2 R^-1 / n (inflated)."""
    p = d.size
    r = np.empty((p, p))
    b = np.empty(p)
    for i in range(p):
        for j in range(p):
            r[i, j] = gf[1 + i, 1 + j] / (d[i] * d[j]) / n
        b[i] = gf[1 + i, 0] / d[i] / n
    lam = np.linalg.eigvalsh(r)[0]
    res[_LAM] = lam
    if not math.isfinite(lam) or lam < pe_min:
        return False
    th = np.linalg.solve(r, b)
    rss = max(gf[0, 0] - n * np.dot(th, b), 0.0)
    s2 = rss / max(n - p, 1)
    cov = np.linalg.inv(r)
    for i in range(p):
        res[i] = th[i] / d[i]
        res[4 + i] = math.sqrt(abs(s2 * cov[i, i] / n * inflation)) / d[i]
    res[_RSS] = rss
    return True


@njit(cache=True)
def _settle(k: int, accepted: bool, held: np.ndarray, out: np.ndarray, none_theta: float) -> None:
    """An accepted fit becomes the held one; a rejected one shows the held estimate (or
    ``none_theta``, infinite sigma and rss when there is none) with this window's PE."""
    res = out[k]
    if accepted:
        res[_STATE] = UPDATED
        held[k, :] = res
    elif held[k, _STATE] == UPDATED:
        res[:_LAM] = held[k, :_LAM]  # theta, sigma, rss
        res[_BIAS:] = held[k, _BIAS:]
        res[_STATE] = HELD
    else:
        res[0:4] = none_theta
        res[4:8] = np.inf
        res[_RSS] = np.inf
        res[_BIAS:] = np.inf
        res[_STATE] = HELD_NONE


@njit("void(f8[:, ::1], i8, i8, f8[:, :, ::1], i8)", cache=True)
def _block_gram(buf: np.ndarray, start: int, n: int, blocks: np.ndarray, b: int) -> None:
    """``blocks[b]`` = rows^T rows of ``buf[start:start + n]``."""
    out = blocks[b]
    out[:, :] = 0.0
    m = buf.shape[1]
    for r in range(start, start + n):
        row = buf[r]
        for i in range(m):
            ri = row[i]
            for j in range(i, m):
                out[i, j] += ri * row[j]
    for i in range(m):
        for j in range(i):
            out[i, j] = out[j, i]


@njit(cache=True)
def _leak_fits(g: np.ndarray, n: int, ref: np.ndarray, pe_leak: float, infl: float,
               sens: np.ndarray, held: np.ndarray, out: np.ndarray) -> int:
    """The flow balance under each leakage hypothesis (rows 0-2 of ``out``, :data:`FITS`
    order) from the window's Gram ``g`` of ``n`` rows, each with its response to the other
    two paths' leakages. Returns the best hypothesis (smallest rss)."""
    za, qa = C_ZA, C_QA
    di = ref[qa]
    for h in range(3):
        col = _LEAK_COL[h]
        dj = ref[col]
        sens[0], sens[1] = g[qa, C_SA] / (di * n), g[col, C_SA] / (dj * n)
        sens[2], sens[3] = g[qa, C_DA] / (di * n), g[col, C_DA] / (dj * n)
        a, b, c = (g[qa, qa] / (di * di * n), g[qa, col] / (di * dj * n),
                   g[col, col] / (dj * dj * n))
        ok = _closed2(a, b, c, g[qa, za] / (di * n), g[col, za] / (dj * n),
                      g[za, za], n, di, dj, pe_leak, infl, sens, out[h])
        if ok:
            # the fit's response to the other two paths' leakages (module doc): a leakage
            # c_j phi_j in z_A moves this fit's coefficient by M_hj c_j
            det = a * c - b * b
            slot = _CROSS
            for j in range(3):
                if j != h:
                    colj = _LEAK_COL[j]
                    out[h, slot] = (a * g[col, colj] / (dj * n) - b * g[qa, colj] / (di * n)) / det / dj
                    slot += 1
        _settle(h, ok, held, out, 0.0)
    best = 0
    for h in range(1, 3):
        if out[h, _RSS] < out[best, _RSS]:
            best = h
    return best


@njit(cache=True)
def _chamber_fit(g: np.ndarray, n: int, best: int, ref: np.ndarray, pe_ch: float,
                 infl: float, sens: np.ndarray, held: np.ndarray, out: np.ndarray) -> None:
    """The stacked chambers' fit (row 3 of ``out``) with the leakage of hypothesis ``best``
    taken out of z."""
    c_i = out[0, 1] if (out[0, _STATE] == UPDATED and best == 0) else 0.0
    c_e1 = out[1, 1] if best == 1 else 0.0
    c_e2 = out[2, 1] if best == 2 else 0.0
    # stacked chambers: phi = [BB, QB] of both, z = z_B - leakage of the chosen hypothesis;
    # the Gram of the stacked problem is the sum of both chambers'
    gw1 = g[:, C_ZB1] - c_i * g[:, C_DB1] - c_e1 * g[:, C_PB1]
    gw2 = g[:, C_ZB2] - c_i * g[:, C_DB2] - c_e2 * g[:, C_PB2]
    zz = (gw1[C_ZB1] - c_i * gw1[C_DB1] - c_e1 * gw1[C_PB1]
          + gw2[C_ZB2] - c_i * gw2[C_DB2] - c_e2 * gw2[C_PB2])
    bi, bq = ref[C_BB1], ref[C_QB1]
    m = 2 * n
    sens[0] = (g[C_BB1, C_S1] + g[C_BB2, C_S2]) / (bi * m)
    sens[1] = (g[C_QB1, C_S1] + g[C_QB2, C_S2]) / (bq * m)
    sens[2] = (g[C_BB1, C_D1] + g[C_BB2, C_D2]) / (bi * m)
    sens[3] = (g[C_QB1, C_D1] + g[C_QB2, C_D2]) / (bq * m)
    ok = _closed2((g[C_BB1, C_BB1] + g[C_BB2, C_BB2]) / (bi * bi * m),
                  (g[C_BB1, C_QB1] + g[C_BB2, C_QB2]) / (bi * bq * m),
                  (g[C_QB1, C_QB1] + g[C_QB2, C_QB2]) / (bq * bq * m),
                  (gw1[C_BB1] + gw2[C_BB2]) / (bi * m), (gw1[C_QB1] + gw2[C_QB2]) / (bq * m),
                  zz, m, bi, bq, pe_ch, infl, sens, out[3])
    _settle(3, ok, held, out, 1.0)


@njit("i8(f8[:, :, ::1], i8, i8, i8, i8, f8[::1], f8[::1], f8[:, ::1], f8[:, ::1])",
      cache=True)
def _window(blocks: np.ndarray, newest: int, nw: int, n: int, nf: int, ref: np.ndarray,
            k: np.ndarray, held: np.ndarray, out: np.ndarray) -> int:
    """All fits of one window (rows of ``out`` in :data:`FITS` order). Gram of the last
    ``n`` rows: the sum of the ``nw`` newest blocks (``newest`` the last one written); the
    force equation's over all blocks (``nf`` rows). ``ref``: the column scales, ``k``:
    (pe_min leak, chambers, force, inflation); ``held``: the last accepted fits (updated in
    place). Returns the best leakage hypothesis (smallest rss)."""
    nb, m = blocks.shape[0], blocks.shape[1]
    g = np.zeros((m, m))
    for i in range(nw):
        g += blocks[(newest - i) % nb]
    gf = np.zeros((5, 5))
    for blk in range(nb):
        for i in range(5):
            for j in range(5):
                gf[i, j] += blocks[blk, _FORCE_IDX[i], _FORCE_IDX[j]]
    pe_leak, pe_ch, pe_force, infl = k[0], k[1], k[2], k[3]
    out[:, :] = 0.0
    sens = np.empty(6)
    sens[4], sens[5] = k[4], k[5]
    best = _leak_fits(g, n, ref, pe_leak, infl, sens, held, out)
    _chamber_fit(g, n, best, ref, pe_ch, infl, sens, held, out)
    d = np.empty(4)
    for i in range(4):
        d[i] = ref[_FORCE_COLS[i]]
    ok = _force(gf, nf, d, pe_force, infl, out[4])
    _settle(4, ok, held, out, 0.0)
    return best


class WindowedLeastSquares:
    def __init__(self, window: int, force_window: int, hop: int, pe_min: dict[str, float],
                 inflation: float, geometry: tuple[float, float]) -> None:
        """``pe_min``: the excitation level per fit family ("leak", "chambers", "force")."""
        self.window = window
        self.force_window = max(force_window, window)
        self.hop = hop
        self.geometry = geometry
        self.buf = np.zeros((self.force_window, regressors.N_COLS))
        self.count = 0
        self.last: WindowResult | None = None
        self._held = np.zeros((len(FITS), _ROW))      # the last accepted fits
        self._out = np.zeros((len(FITS), _ROW))
        #: (PE levels, inflation, the supply offset's and droop's largest sizes)
        self._k = np.array([pe_min["leak"], pe_min["chambers"], pe_min["force"], inflation,
                            0.0, 0.0])
        self._pe = (pe_min["leak"],) * 3 + (pe_min["chambers"], pe_min["force"])
        if window % hop or self.force_window % hop:
            raise ValueError(f"the windows ({window}, {self.force_window} samples) must be whole "
                             f"multiples of the hop ({hop} samples)")
        #: Gram matrices of the hop-long blocks of rows in :attr:`buf`, block i = rows
        #: [i hop, (i + 1) hop): a window's Gram is the sum of its blocks'
        self._blocks = np.zeros((self.force_window // hop, regressors.N_COLS, regressors.N_COLS))

    def set_supply_error(self, offset_pa: float, droop_pa_per_m3_per_s: float) -> None:
        """The largest supply offset and droop the estimates' bias bounds cover."""
        self._k[4], self._k[5] = offset_pa, droop_pa_per_m3_per_s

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
        if self.count % self.hop:
            return None
        # a block of ``hop`` rows is complete: its Gram matrix, once
        newest = (self.count // self.hop - 1) % self._blocks.shape[0]
        _block_gram(self.buf, newest * self.hop, self.hop, self._blocks, newest)
        if self.count < self.force_window:
            return None
        best = _window(self._blocks, newest, self.window // self.hop, self.window,
                       self.force_window, REF, self._k, self._held, self._out)
        fits = [self._fit(i, 4 if name == "force" else 2) for i, name in enumerate(FITS)]
        res = WindowResult(t_s, dict(zip(HYPOTHESES, fits[:3], strict=True)), fits[3], fits[4],
                           HYPOTHESES[best],
                           {name: f.reason for name, f in zip(FITS, fits, strict=True)})
        self.last = res
        return res

    def _fit(self, i: int, p: int) -> Fit:
        o = self._out[i].tolist()
        lam = o[_LAM]
        if o[_STATE] == UPDATED:
            reason = "updated"
        else:
            reason = f"held: low excitation (lambda_min {lam:.3g} < {self._pe[i]:.3g})"
        cross = tuple(o[_CROSS:_CROSS + 2]) if i < len(HYPOTHESES) else ()
        return Fit(tuple(o[0:p]), tuple(o[4:4 + p]), tuple(o[_BIAS:_BIAS + p]), cross,
                   o[_RSS], lam, o[_STATE] == UPDATED, reason,
                   o[_COV] if p == 2 else math.nan)
