"""The monitor's per-sample numerics as two compiled calls (numba, signatures fixed).

:meth:`FaultMonitor.step <service.fdi.monitor.FaultMonitor.step>` runs, per sample,

1. :func:`front`: the spool model, and the regressor row written straight into the
   batch-LS ring buffer (service/fdi/regressors.py);
2. the batch-LS window when one is due, in Python (service/fdi/bls.py), which may update
   the residuals' coefficients and the slow estimates;
3. :func:`back`: all variants' reconstructions (service/fdi/arsr.py), the stuck check and
   (service/fdi/sensors.py); the observer bank follows (service/fdi/observers.py).

Each stage is the same function the unit tests exercise one by one; fusing them only
saves the Python calls in between (docs/recording.md, "Speed").
"""

import numpy as np
from numba import njit  # explicit signatures: compiled (or loaded from cache) at import

from service.fdi.arsr import residuals_step
from service.fdi.regressors import regressor_row as _row
from service.fdi.regressors import spool_step as _spool_step
from service.fdi.sensors import stuck_step as _stuck_step


@njit(
    "f8(f8, f8, f8, f8, f8, i8, f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], "
    "f8[:, ::1], f8[::1], f8[:, ::1], i8)",
    cache=True)
def front(x: float, p1: float, p2: float, v: float, u: float, periods: int,
          spool: np.ndarray, spool_k: np.ndarray, consts: np.ndarray, h1: np.ndarray,
          h2: np.ndarray, started: np.ndarray, mat: np.ndarray, stack: np.ndarray,
          buf: np.ndarray, slot: int) -> float:
    """Spool position x_v of this sample (then advanced with the applied command u), and
    the regressor row into ``buf[slot]``. Returns x_v.

    ``periods`` > 1: sensor frames were lost. The node held the command it had (u, the
    last one sent) through the missing periods: the spool model is advanced through them
    with it, and the filters decay over the whole gap (their input held)."""
    for _ in range(periods - 1):
        _spool_step(spool, spool_k, u)
    xv = _spool_step(spool, spool_k, u)
    _row(x, p1, p2, v, xv, consts, h1, h2, started, mat, stack, buf[slot], periods)
    return xv


@njit(
    "UniTuple(i8, 2)(f8, f8, f8, f8, f8, f8[::1], f8[:, ::1], f8[:, :, ::1], "
    "f8[:, ::1], f8[::1], f8[::1], f8, f8[::1], f8[::1], i8, b1)",
    cache=True)
def back(x: float, p1: float, p2: float, v: float, xv: float, mc: np.ndarray,
         coef: np.ndarray, pstate: np.ndarray, vstate: np.ndarray, pg: np.ndarray,
         vg: np.ndarray, jump_threshold: float, stuck_last: np.ndarray,
         stuck_count: np.ndarray, stuck_samples: int, moving: bool) -> tuple[int, int]:
    """(residual flags of :func:`residuals_step`, stuck channel or -1)."""
    flags = residuals_step(x, p1, p2, v, xv, mc, coef, pstate, vstate, pg, vg, jump_threshold)
    stuck = _stuck_step(stuck_last, stuck_count, x, p1, p2, moving, stuck_samples)
    return flags, stuck
