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

#: the columns of :attr:`ClosedLoopRun.samples`
SAMPLE_COLUMNS = ("t_s", "position_m", "p1_pa", "p2_pa", "velocity_m_per_s", "command",
                  "supply_pa")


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
    #: what the service log holds per sample (measured, never the truth), with
    #: ``record_samples``: t_s, position_m, p1_pa, p2_pa, velocity_m_per_s, command, supply_pa
    samples: dict[str, np.ndarray] | None = None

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
                    record_samples: bool = False) -> ClosedLoopRun:
    """Run ``scenario`` with the service's pipeline in the loop; truth recorded per sample.
    ``step_clock`` (e.g. ``time.perf_counter_ns``): time each ``Pipeline.step`` with it
    (``ClosedLoopRun.step_ns``) and keep the measurements (for benchmarks);
    ``record_samples``: keep the service's samples as its log would (``samples``)."""
    axis = build_axis(scenario, service=service, plant=plant)
    sim, pipe = axis.sim, axis.pipeline()
    n = axis.periods
    out = {k: np.empty(n) for k in ("t", "x", "r", "u", "p1", "p2", "sat")}
    theta = np.empty((n, pipe.theta_hat.size))
    logged = np.full((7, n), np.nan) if record_samples else None
    last_supply = np.nan
    step_ns = np.zeros(n, dtype=np.int64)
    measurements: list[Measurement] = []
    events: list[tuple[float, ServiceEvent]] = []
    pending = 0.0
    supply_s = axis.node_cfg.supply_period_s
    supply_every = round(supply_s / service.runtime.period_s) if supply_s else 0
    supply_sum, readings = 0.0, 0
    mark_m = axis.node_cfg.reference_mark_m
    mark = MarkSwitch(mark_m) if mark_m is not None else None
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
        if res.events:
            events += [(sim.t_s, e) for e in res.events]
        theta[k] = pipe.theta_hat
        if logged is not None:
            logged[:, k] = (sim.t_s, m.position_m, m.p1_pa, m.p2_pa,
                            res.velocity_estimate_m_per_s, res.command, last_supply)
        if supply_every:  # as the node sends SUPPLY_DATA, after the sensor frame
            supply_sum += sim.supply_reading_pa()
            readings += 1
            if k % supply_every == 0:
                pipe.set_supply_pressure(sim.t_s, supply_sum / readings)
                last_supply = supply_sum / readings
                supply_sum, readings = 0.0, 0
        sim.step(pending)
        pending = res.command
    return ClosedLoopRun(out["t"], out["x"], out["r"], out["u"], out["p1"], out["p2"], theta,
                         out["sat"].astype(bool), pipe.accommodation_started_s, pipe, step_ns,
                         measurements, tuple(events),
                         None if logged is None else dict(zip(SAMPLE_COLUMNS, logged, strict=True)))
