"""The healthy edges of the batch-LS component test learnt from healthy runs
(docs/normal_behaviour.md, "The component test's sets").

The component test (service/fdi/isolation.py) alarms when a window's estimate of the bulk
modulus or the flow gain leaves its healthy set with confidence: for air, the estimate plus
``k_sigma`` sd (and its bias) below ``min x (1 - relative_margin)``; for water, the estimate
minus that above ``max x (1 + relative_margin)``; for a valve-gain loss, the flow-gain
factor plus its confidence below ``min / nominal x (1 - relative_margin)``. The sets come
from the config or the commissioning's identification, which sees one trajectory. On
another, the effective bulk modulus of an axis with air (its stiffness rises with the
pressure) and the flow gain of a valve whose gain varies over its stroke read differently,
and a healthy window can leave a set the identification made narrow.

Learning runs the same monitor over healthy logs (service/commissioning/normal.py) and
records, per accepted window, the three confidence edges the test compares. An edge is
widened, never narrowed, so that every learnt window passes, and further by the largest
amount one log's extreme went beyond the extremes of the other logs (leave one log out,
as the residuals' spread is judged: what a run not learnt from reaches beyond the runs
that were). With one log there is no held-out log and the widening is to its extremes.
The learnt edges replace the sets' in the component test only (``fdi.bls.learnt_*``):
the sets themselves, which bound the adaptive estimates the reconstructions take, stay as
commissioned, so a fault is not absorbed further into the model.
"""

from dataclasses import dataclass, field

from service.config import FdiConfig, ModelConfig
from service.fdi.identification import Estimates


@dataclass(slots=True)
class WindowEdges:
    """Per log, per accepted window: (bulk modulus upper edge [Pa], bulk modulus lower edge
    [Pa], flow-gain factor upper edge), the values the component test compares with its
    sets."""

    logs: list[list[tuple[float, float, float]]] = field(default_factory=list)

    def new_log(self) -> None:
        self.logs.append([])

    def add(self, e: Estimates, fdi: FdiConfig) -> None:
        k = fdi.bls.k_sigma
        wide = k * e.bulk_modulus_sd + e.bulk_modulus_bias
        self.logs[-1].append((e.bulk_modulus_pa + wide, e.bulk_modulus_pa - wide,
                              e.flow_gain_factor + k * e.flow_gain_sd + e.flow_gain_bias))


def _beyond(per_log: list[list[float]], lowest: bool) -> tuple[float, float]:
    """(extreme over all logs, the largest amount one log's extreme went beyond the other
    logs' extreme) of one edge; ``lowest``: the minimum side."""
    sign = 1.0 if lowest else -1.0
    extremes = [sign * min(sign * v for v in values) for values in per_log if values]
    overall = sign * min(sign * v for v in extremes)
    held_out = 0.0
    for i, own in enumerate(extremes):
        others = extremes[:i] + extremes[i + 1:]
        if others:
            rest = sign * min(sign * v for v in others)
            held_out = max(held_out, sign * (rest - own))
    return overall, held_out


def learnt_sets(model: ModelConfig, fdi: FdiConfig, edges: WindowEdges) -> dict[str, float]:
    """The component test's healthy edges widened to what the healthy windows need, as the
    ``fdi.bls`` keys ``learnt_bulk_modulus_min_pa``, ``learnt_bulk_modulus_max_pa`` and
    ``learnt_flow_gain_factor_min`` (only those widened; empty: no window, or nothing to
    widen). The edges widened from are the config's (learnt earlier, else the sets')."""
    logs = [w for w in edges.logs if w]
    if not logs:
        return {}
    bls, b, q = fdi.bls, model.bulk_modulus_pa, model.flow_gain_m3_per_s_sqrt_pa
    marg = bls.relative_margin
    b_min = b.min if bls.learnt_bulk_modulus_min_pa is None else bls.learnt_bulk_modulus_min_pa
    b_max = b.max if bls.learnt_bulk_modulus_max_pa is None else bls.learnt_bulk_modulus_max_pa
    q_min = (q.min / q.nominal if bls.learnt_flow_gain_factor_min is None
             else bls.learnt_flow_gain_factor_min)
    out: dict[str, float] = {}
    upper, drop = _beyond([[w[0] for w in log] for log in logs], lowest=True)
    if (need := max(upper - drop, 0.0) / (1.0 - marg)) < b_min:
        out["learnt_bulk_modulus_min_pa"] = need
    lower, rise = _beyond([[w[1] for w in log] for log in logs], lowest=False)
    if (need := (lower + rise) / (1.0 + marg)) > b_max:
        out["learnt_bulk_modulus_max_pa"] = need
    gain, gain_drop = _beyond([[w[2] for w in log] for log in logs], lowest=True)
    if (need := max(gain - gain_drop, 0.0) / (1.0 - marg)) < q_min:
        out["learnt_flow_gain_factor_min"] = need
    return out
