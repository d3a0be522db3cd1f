"""Closed loop with the plant in-process (no bus): ARC tracks, beats the PID baseline,
stays stable with estimates in bounds at the corners of the uncertainty set."""

import dataclasses

import numpy as np
import pytest

from service.config import ServiceConfig, load_service_config
from service.model import ScaledModel
from sim_node.harness import ClosedLoopRun, run_closed_loop
from sim_node.params import PlantOverrides
from sim_node.scenario import load_scenario


@pytest.fixture(scope="module")
def cfg() -> ServiceConfig:
    return load_service_config()


@pytest.fixture(scope="module")
def healthy_runs(cfg: ServiceConfig) -> dict[str, ClosedLoopRun]:
    sc = load_scenario("healthy")
    return {c: run_closed_loop(sc, dataclasses.replace(cfg, controller=c)) for c in ("arc", "pid")}


def test_arc_tracks_the_reference_sinusoid(healthy_runs: dict[str, ClosedLoopRun]) -> None:
    arc = healthy_runs["arc"]
    assert arc.rms(2.0) <= 0.5e-3
    assert arc.max_abs(2.0) <= 1.0e-3
    assert not arc.saturated[2000:].any()


def test_arc_beats_the_pid_baseline_3x(healthy_runs: dict[str, ClosedLoopRun]) -> None:
    arc, pid = healthy_runs["arc"], healthy_runs["pid"]
    assert pid.rms(2.0) >= 3.0 * arc.rms(2.0), (arc.rms(2.0), pid.rms(2.0))


def test_point_to_point_settles(cfg: ServiceConfig) -> None:
    run = run_closed_loop(dataclasses.replace(load_scenario("point_to_point"), duration_s=6.0), cfg)
    # end of each dwell (t = 2, 4, 6 s): at rest on target
    for t_end in (1.999, 3.999, 5.999):
        k = round(t_end / 1e-3)
        assert abs(run.error_m[k]) < 20e-6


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


@pytest.mark.parametrize("corner", range(len(CORNERS)))
def test_stable_with_estimates_in_bounds_at_uncertainty_corners(cfg: ServiceConfig, corner: int) -> None:
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=10.0, seed=corner + 3,
                             plant=CORNERS[corner])
    run = run_closed_loop(sc, cfg)
    model = ScaledModel(cfg.model, cfg.arc.pressure_scale_pa)
    assert np.all(run.theta_hat >= model.theta.lower) and np.all(run.theta_hat <= model.theta.upper)
    assert np.all(np.isfinite(run.position_m))
    assert run.rms(2.0) <= 0.5e-3
