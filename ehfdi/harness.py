"""In-process closed loop without a bus: the simulator and the service pipeline.

Same timing as over CAN (sim_node/node.py): the command computed from the sample at t_k
acts over [t_k+1, t_k+2]. Used by tests, benchmarks and the Monte Carlo evaluation.
"""

import dataclasses
from dataclasses import dataclass

import numpy as np

from ehfdi.scenario import Scenario
from service.config import ServiceConfig
from service.device import Measurement
from service.pipeline import Pipeline
from sim_node.params import PlantConfig, load_plant
from sim_node.simulator import Simulator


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
                    plant: PlantConfig | None = None) -> ClosedLoopRun:
    """Run ``scenario`` with the service's pipeline in the loop; truth recorded per sample."""
    base = plant if plant is not None else load_plant()
    sim = Simulator(base.with_overrides(scenario.plant), scenario.seed, scenario.schedule())
    pipe = Pipeline(dataclasses.replace(service, trajectory=scenario.trajectory))
    n = round(scenario.duration_s / sim.period_s)
    out = {k: np.empty(n) for k in ("t", "x", "r", "u", "p1", "p2", "sat")}
    theta = np.empty((n, pipe.theta_hat.size))
    pending = 0.0
    for k in range(n):
        st = sim.state
        r = sim.measure()
        res = pipe.step(sim.t_s, Measurement(r.position_m, r.p1_pa, r.p2_pa))
        out["t"][k], out["x"][k], out["r"][k] = sim.t_s, st.position_m, res.reference_m
        out["u"][k], out["p1"][k], out["p2"][k] = res.command, st.p1_pa, st.p2_pa
        out["sat"][k] = res.saturated
        theta[k] = pipe.theta_hat
        sim.step(pending)
        pending = res.command
    return ClosedLoopRun(out["t"], out["x"], out["r"], out["u"], out["p1"], out["p2"], theta,
                         out["sat"].astype(bool), pipe.accommodation_started_s, pipe)
