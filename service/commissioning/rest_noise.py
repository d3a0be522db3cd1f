"""Sensor noise at rest, from healthy logs' dwells (the identification's ``realism:``
levels; service/commissioning/identify.py, docs/commissioning.md)."""

import math
from collections.abc import Mapping, Sequence

import numpy as np

#: rest, for the noise levels: the reference still for this long (a dwell), its first
#: half skipped (the axis settles)
REST_MIN_S = 0.5


def noise_at_rest(logs: Sequence[Mapping[str, np.ndarray]]
                  ) -> tuple[float | None, float | None, float]:
    """Sensor noise at rest: over each dwell (the reference still for REST_MIN_S), its
    second half, the readings' differences from one sample to the next over sqrt 2 (white
    noise of sd s has differences of sd s sqrt 2; the axis' own slow creep under the loop
    adds next to nothing to a one-sample difference); pooled over the dwells of all logs."""
    pos: list[np.ndarray] = []
    pre: list[np.ndarray] = []
    rest = 0.0
    for log in logs:
        rest += _dwells(log, pos, pre)
    if not pos:
        return None, None, 0.0
    return (float(np.std(np.concatenate(pos))), float(np.std(np.concatenate(pre))), rest)


def _dwells(log: Mapping[str, np.ndarray], pos: list[np.ndarray], pre: list[np.ndarray]
            ) -> float:
    """Appends each dwell's (second half's) one-sample differences over sqrt 2 to ``pos``
    (position) and ``pre`` (P1, P2); returns the time at rest taken."""
    t_s, x, p1, p2 = log["t_s"], log["position_m"], log["p1_pa"], log["p2_pa"]
    still = np.abs(log["reference_velocity_m_per_s"]) == 0.0
    rest = 0.0
    k, n = 0, len(t_s)
    while k < n:
        if not still[k]:
            k += 1
            continue
        j = k
        while j < n and still[j]:
            j += 1
        if t_s[j - 1] - t_s[k] >= REST_MIN_S:
            half = (k + j) // 2
            tt = t_s[half:j]
            rest += float(tt[-1] - tt[0])
            for sig, acc in ((x, pos), (p1, pre), (p2, pre)):
                acc.append(np.diff(sig[half:j]) / math.sqrt(2.0))
        k = j
    return rest
