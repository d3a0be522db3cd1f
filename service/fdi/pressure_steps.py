"""The pressure-step rule of the signature table (docs/fdi.md, section S): a step in one
pressure reading only is that sensor's bias, its size the jump."""

from typing import NamedTuple

import numpy as np

from dbc.messages import IsolatedFault
from service.config import FdiConfig
from service.fdi import arsr
from service.fdi.decision import Decision, Detector

_JUMP = Detector.JUMP


class PressureStep(NamedTuple):
    """A confirmed one-channel pressure step: that sensor's bias and its size."""

    fault: IsolatedFault
    size_pa: float
    t_s: float


class _PendingStep(NamedTuple):
    channel: int  # 0: P1, 1: P2
    fault: IsolatedFault
    size_pa: float
    since_s: float


class PressureStepCheck:
    """A step in one pressure reading only: that sensor's bias (size = the jump), seen by
    each variant in its own reconstructions (docs/fdi.md, section S).

    Confirmed over ``jump_confirm_s``: the other channel's residual must stay inside its
    threshold and the stepping channel must not keep stepping (a contamination makes both
    channels' innovations grow, sample after sample)."""

    def __init__(self, fdi: FdiConfig, variants: int, reported: int) -> None:
        self.cfg = fdi
        self._pending: list[_PendingStep | None] = [None] * variants
        self._reported = reported
        #: a step is being confirmed in some variant
        self.any_pending = False
        #: the last confirmed step of the reported variant, latched or not
        self.last: PressureStep | None = None

    @property
    def pending(self) -> bool:
        """A step is being confirmed in the reported variant."""
        return self._pending[self._reported] is not None

    def check(self, t_s: float, pstate: np.ndarray, decisions: list[Decision]) -> None:
        """One sample: ``pstate`` (variants, 2, fields) the pressure reconstructions,
        ``decisions`` in the same variant order."""
        c = self.cfg
        for i, decision in enumerate(decisions):
            chans = pstate[i]
            pending = self._pending[i]
            if pending is not None:
                me, other = chans[pending.channel], chans[1 - pending.channel]
                if (abs(other[arsr.RES]) > other[arsr.THR]
                        or abs(me[arsr.JUMP]) > c.jump.jump_other_ratio * abs(pending.size_pa)):
                    self._pending[i] = None
                elif t_s - pending.since_s >= c.jump.jump_confirm_s:
                    decision.isolate(t_s, pending.fault, pending.size_pa)
                    if i == self._reported:
                        self.last = PressureStep(pending.fault, pending.size_pa, t_s)
                    self._pending[i] = None
                continue
            j1, j2 = float(chans[0, arsr.JUMP]), float(chans[1, arsr.JUMP])
            for channel, fault, mine, others in ((0, IsolatedFault.P1_SENSOR_BIAS, j1, j2),
                                                 (1, IsolatedFault.P2_SENSOR_BIAS, j2, j1)):
                if abs(mine) > c.jump.jump_threshold_pa and abs(others) < c.jump.jump_other_ratio * abs(mine):
                    decision.detect(t_s, _JUMP, fault)
                    self._pending[i] = _PendingStep(channel, fault, mine, t_s)
                    break
        self.any_pending = any(p is not None for p in self._pending)
