"""The stuck-sensor check (docs/fdi.md section S): a reading that repeats exactly for
``stuck_samples`` samples while the axis moves (with 1 um / 5 kPa noise on 1 um / 1 kPa
resolution a live sensor never does). Drifts and biases: service/fdi/observers.py.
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


#: the compiled helper as the fused kernels (``service/fdi/kernels.py``) import it
stuck_step = _stuck_step
