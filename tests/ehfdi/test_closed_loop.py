"""Closed loop with the plant in-process (no bus): ARC tracks, beats the PID baseline,
stays stable with its estimates inside their sets at the corners of the uncertainty set."""

import dataclasses

import numpy as np
import pytest

from ehfdi.harness import ClosedLoopRun, run_closed_loop
from ehfdi.scenario import load_scenario
from service.config import ServiceConfig
from service.model import ScaledModel
from sim_node.params import PlantOverrides


@pytest.fixture(scope="module")
def healthy_runs(cfg: ServiceConfig) -> dict[str, ClosedLoopRun]:
    sc = load_scenario("healthy")
    return {c: run_closed_loop(sc, dataclasses.replace(cfg, controller=c)) for c in ("arc", "pid")}


# Healthy sine, tracking error 2-20 s from the simulator's truth, measured: this run (nominal
# plant, seed 1) RMS 0.0246 mm, max 0.105 mm; nominal plant seeds 1-10 RMS <= 0.0246 mm,
# max <= 0.105 mm; seeded draws of the plant inside the service's sets (draw_plant 1-20)
# RMS <= 0.0298 mm, max <= 0.119 mm. Bounds: 1.5x the largest (the requirement, ARC RMS
# <= 0.5 mm, is 20x above what it does and would not see a regression).
RMS_BOUND_M = 1.5 * 0.0298e-3
MAX_BOUND_M = 1.5 * 0.119e-3


@pytest.mark.slow
def test_arc_tracks_the_reference_sinusoid(healthy_runs: dict[str, ClosedLoopRun]) -> None:
    arc = healthy_runs["arc"]
    assert arc.rms(2.0) <= RMS_BOUND_M, arc.rms(2.0)
    assert arc.max_abs(2.0) <= MAX_BOUND_M, arc.max_abs(2.0)
    assert not arc.saturated[2000:].any()


def test_arc_beats_the_pid_baseline_2x(healthy_runs: dict[str, ClosedLoopRun]) -> None:
    arc, pid = healthy_runs["arc"], healthy_runs["pid"]
    # measured 2.00x here, 2.00-2.37x over seeds 1-10 with the gains designed for the spool
    # and sensor margins (docs/controller.md, "Margins"; 3.46-4.00x with the earlier,
    # faster gains, which limit-cycle at half the corners of the realism set); bound 1.8x
    assert pid.rms(2.0) >= 1.8 * arc.rms(2.0), (arc.rms(2.0), pid.rms(2.0))


def test_point_to_point_settles(cfg: ServiceConfig) -> None:
    run = run_closed_loop(dataclasses.replace(load_scenario("point_to_point"), duration_s=6.0), cfg)
    # end of each dwell (t = 2, 4, 6 s): at rest on target. Measured |e| (um) at 2 / 4 / 6 s:
    # 16.6 / 1.5 / 30.9 with this seed (1), at most 31.3 / 14.4 / 32.9 over seeds 1-5;
    # bound 1.5x the largest
    for t_end in (1.999, 3.999, 5.999):
        k = round(t_end / 1e-3)
        assert abs(run.error_m[k]) < 50e-6


CORNERS = [
    PlantOverrides(mass_kg=30.0, bulk_modulus_pa=2.8e8, flow_gain_factor=1.1,
                   viscous_damping_n_s_per_m=20.0, internal_leakage_m3_per_s_pa=0.0),
    PlantOverrides(mass_kg=60.0, bulk_modulus_pa=1.4e8, flow_gain_factor=0.9,
                   viscous_damping_n_s_per_m=100.0, internal_leakage_m3_per_s_pa=5e-13),
    PlantOverrides(mass_kg=30.0, bulk_modulus_pa=1.4e8, flow_gain_factor=0.9,
                   viscous_damping_n_s_per_m=100.0, internal_leakage_m3_per_s_pa=5e-13),
    PlantOverrides(mass_kg=60.0, bulk_modulus_pa=2.8e8, flow_gain_factor=1.1,
                   viscous_damping_n_s_per_m=20.0, internal_leakage_m3_per_s_pa=0.0),
]


@pytest.mark.slow
@pytest.mark.parametrize("corner", range(len(CORNERS)))
def test_stable_with_estimates_inside_their_sets_at_uncertainty_corners(cfg: ServiceConfig,
                                                                       corner: int) -> None:
    """At each corner of the uncertainty set the loop tracks and the adaptation stays inside
    the parameter sets by itself, without the projection having to act. (Checking that
    theta_hat is within its bounds would be vacuous: the projection clips into them.)
    Measured, 4 corners x seeds corner+3, +13, +23, 10 s: RMS 2-10 s 0.039-0.086 mm; every
    estimate at least 19.8 % of its set's width away from both bounds at all times; the
    largest move of some estimate from nominal 15.8-30 % of its width (the adaptation
    works: a frozen one would pass the first check). Bounds: 1.5x margin on each."""
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=10.0, seed=corner + 3,
                             plant=CORNERS[corner])
    run = run_closed_loop(sc, cfg)
    model = ScaledModel(cfg.model, cfg.arc.pressure_scale_pa)
    lo, hi = model.theta.lower, model.theta.upper
    inside = np.minimum(run.theta_hat - lo, hi - run.theta_hat) / (hi - lo)
    assert inside.min() >= 0.198 / 1.5, inside.min(axis=0)
    moved = np.abs(run.theta_hat - model.theta.nominal).max(axis=0) / (hi - lo)
    assert moved.max() >= 0.158 / 1.5, moved
    assert np.all(np.isfinite(run.position_m))
    assert run.rms(2.0) <= 1.5 * 0.086e-3, run.rms(2.0)
