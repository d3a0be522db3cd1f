"""In-process closed loop without a bus: the simulator and the service pipeline.

Same timing as over CAN (sim_node/node.py): the command computed from the sample at t_k
acts over [t_k+1, t_k+2]. Used by tests, benchmarks and the Monte Carlo evaluation.
"""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ehfdi.scenario import Scenario
from ehfdi.wiring import build_axis
from service.config import ServiceConfig
from service.device import Measurement
from service.events import ServiceEvent
from service.pipeline import Pipeline
from sim_node.node import MarkSwitch
from sim_node.params import PlantConfig


@dataclass(frozen=True, slots=True)
class ClosedLoopRun:
    t_s: np.ndarray
    position_m: np.ndarray
    reference_m: np.ndarray
    command: np.ndarray
    p1_pa: np.ndarray
    p2_pa: np.ndarray
    theta_hat: np.ndarray
    saturated: np.ndarray
    accommodation_started_s: float | None = None
    pipeline: Pipeline | None = None  # as it ended (estimates, monitor, accommodation)
    step_ns: np.ndarray | None = None  # per sample, with a step clock
    measurements: list[Measurement] | None = None  # as stepped, with a step clock
    events: tuple[tuple[float, ServiceEvent], ...] = ()  # (service time, event) of the run
    #: what the service's log would hold per sample (``service_samples``): the arrays
    #: ``ehfdi identify`` and ``ehfdi learn`` read from a log's samples
    samples: dict[str, np.ndarray] | None = None
    #: the position the service believes per sample (its reading as corrected)
    believed_m: np.ndarray | None = None

    @property
    def error_m(self) -> np.ndarray:
        e: np.ndarray = self.position_m - self.reference_m
        return e

    def rms(self, t_from_s: float, t_to_s: float | None = None) -> float:
        sel = (self.t_s >= t_from_s) & (self.t_s <= (t_to_s if t_to_s is not None else np.inf))
        e = self.error_m[sel]
        return float(np.sqrt(np.mean(e * e)))

    def max_abs(self, t_from_s: float) -> float:
        return float(np.max(np.abs(self.error_m[self.t_s >= t_from_s])))


def run_closed_loop(scenario: Scenario, service: ServiceConfig,
                    plant: PlantConfig | None = None,
                    step_clock: Callable[[], int] | None = None,
                    service_samples: bool = False) -> ClosedLoopRun:
    """Run ``scenario`` with the service's pipeline in the loop; truth recorded per sample.
    ``step_clock`` (e.g. ``time.perf_counter_ns``): time each ``Pipeline.step`` with it
    (``ClosedLoopRun.step_ns``) and keep the measurements (for benchmarks);
    ``service_samples``: keep what the service would log per sample (``samples``)."""
    axis = build_axis(scenario, service=service, plant=plant)
    sim, pipe = axis.sim, axis.pipeline()
    pipe.test_permitted = True  # the simulated node stands in for the machine: it permits
    n = axis.periods
    out = {k: np.empty(n) for k in ("t", "x", "r", "u", "p1", "p2", "sat", "b")}
    theta = np.empty((n, pipe.theta_hat.size))
    step_ns = np.zeros(n, dtype=np.int64)
    measurements: list[Measurement] = []
    events: list[tuple[float, ServiceEvent]] = []
    pending = 0.0
    supply_s = axis.node_cfg.supply_period_s
    supply_every = round(supply_s / service.runtime.period_s) if supply_s else 0
    supply_sum, readings = 0.0, 0
    mark_m = axis.node_cfg.reference_mark_m
    mark = MarkSwitch(mark_m) if mark_m is not None else None
    tap = _SampleTap(n) if service_samples else None
    for k in range(n):
        st = sim.state
        r = sim.measure()
        m = Measurement(r.position_m, r.p1_pa, r.p2_pa,
                        mark is not None and mark.passed(st.position_m))
        if step_clock is None:
            res = pipe.step(sim.t_s, m)
        else:
            t0 = step_clock()
            res = pipe.step(sim.t_s, m)
            step_ns[k] = step_clock() - t0
            measurements.append(m)
        out["t"][k], out["x"][k], out["r"][k] = sim.t_s, st.position_m, res.reference_m
        out["u"][k], out["p1"][k], out["p2"][k] = res.command, st.p1_pa, st.p2_pa
        out["sat"][k] = res.saturated
        believed = pipe.last_measurement
        out["b"][k] = believed.position_m if believed is not None else np.nan
        if res.events:
            events += [(sim.t_s, e) for e in res.events]
        theta[k] = pipe.theta_hat
        if tap is not None:
            tap.take(k, sim.t_s, pipe, res.command, res.velocity_estimate_m_per_s)
        if supply_every:  # as the node sends SUPPLY_DATA, after the sensor frame
            supply_sum += sim.supply_reading_pa()
            readings += 1
            if k % supply_every == 0:
                pipe.set_supply_pressure(sim.t_s, supply_sum / readings)
                if tap is not None:
                    tap.supply_pa = supply_sum / readings
                supply_sum, readings = 0.0, 0
        sim.step(pending)
        pending = res.command
    return ClosedLoopRun(out["t"], out["x"], out["r"], out["u"], out["p1"], out["p2"], theta,
                         out["sat"].astype(bool), pipe.accommodation_started_s, pipe, step_ns,
                         measurements, tuple(events), tap.arrays if tap is not None else None,
                         out["b"])


class _SampleTap:
    """The service's per-sample log entries as arrays (the keys of ``ehfdi identify``'s
    samples): the measurement as the pipeline used it, its velocity estimate, the command
    sent, the reference's velocity, the latest supply reading (NaN: none yet)."""

    KEYS = ("t_s", "position_m", "p1_pa", "p2_pa", "velocity_m_per_s", "command",
            "reference_velocity_m_per_s", "supply_pa")

    def __init__(self, n: int) -> None:
        self.arrays = {k: np.full(n, np.nan) for k in self.KEYS}
        self.supply_pa = np.nan

    def take(self, k: int, t_s: float, pipe: Pipeline, command: float, v: float) -> None:
        m, ref, a = pipe.last_measurement, pipe.last_reference, self.arrays
        assert m is not None and ref is not None
        a["t_s"][k], a["position_m"][k], a["p1_pa"][k], a["p2_pa"][k] = (
            t_s, m.position_m, m.p1_pa, m.p2_pa)
        a["velocity_m_per_s"][k], a["command"][k] = v, command
        a["reference_velocity_m_per_s"][k], a["supply_pa"][k] = ref.velocity_m_per_s, self.supply_pa
