"""The axis's reference (index) mark as an absolute fix of the position reading: each pass
gives the reading's offset at that instant, and a drift correction is fitted to the last
passes (docs/accommodation.md, "Reference mark")."""

from collections import deque

import numpy as np

from service.device import Measurement

#: the reference-mark fixes a drift correction is fitted to (a weighted straight line:
#: offset and rate), the last ones: the fitted offset's variance falls as (4N - 2)/(N(N+1))
#: of one fix's, 0.52 at 6 (0.35 at 10), and a drift rate that changes biases a longer fit
MARK_FIT_PASSES = 6
#: one fix's error floor [m]: a position transducer's resolution (the pass's own error is
#: the rod's travel within the sample it fell in, uniform: variance travel^2 / 12)
MARK_FLOOR_M = 1e-6


class ReferenceMark:
    """The passes of the mark (None: the axis has none), and the fixes of a drift
    correction: the last anchor (an absolute fix or the correction's start)."""

    def __init__(self, mark_m: float | None) -> None:
        self.mark_m = mark_m
        #: this sample's fix: (the reading's offset [m], its variance [m^2]), None: no pass
        self.fix: tuple[float, float] | None = None
        #: the last pass: (time, the reading's offset then [m])
        self.last_pass: tuple[float, float] | None = None
        self._last_raw_m: float | None = None
        #: the last absolute fix under a drift correction: when, and the offset then [m]
        self.anchor_s: float | None = None
        self.anchor_m = 0.0
        #: passes used by a drift correction
        self.seen = 0
        #: the fixes of the drift correction: (time, the reading's offset, its variance)
        self.fixes: deque[tuple[float, float, float]] = deque(maxlen=MARK_FIT_PASSES)

    def observe(self, t_s: float, m: Measurement) -> None:
        """This sample's reading: a pass of the mark gives a fix (see :attr:`fix`)."""
        self.fix = None
        mark = self.mark_m
        if mark is None:
            return  # (the fix stays None: the axis has no mark)
        if m.reference_mark and self._last_raw_m is not None:
            # the rod passed the mark during the last period, on average half a period
            # before this sample: the rod is now at the mark plus half the period's travel
            travel = m.position_m - self._last_raw_m
            offset = m.position_m - (mark + 0.5 * travel)
            self.fix = (offset, travel * travel / 12.0 + MARK_FLOOR_M * MARK_FLOOR_M)
            self.last_pass = (t_s, offset)
        self._last_raw_m = m.position_m


def line_fit(fixes: "deque[tuple[float, float, float]]", t_s: float) -> tuple[float, float] | None:
    """(value at ``t_s``, slope) of the straight line through ``fixes`` (time, value,
    variance), weighted by the inverse variances; None with fewer than two."""
    if len(fixes) < 2:
        return None
    t, y, var = np.array(fixes).T
    slope, value = np.polyfit(t - t_s, y, 1, w=1.0 / np.sqrt(var))
    return float(value), float(slope)
