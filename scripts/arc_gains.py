#!/usr/bin/env python
"""The ARC's gains designed for the identified axis, checked (docs/controller_gains.md).

For the datasheet axis and a few drawn axes (ehfdi.evaluation.draw_plant, seeds 1-3):
the valve is commissioned (its spool setpoint and reading simulated exactly, 14-bit
readings, and fitted by service.commissioning.identify.identify_valve), the gains designed
for the identified valve and the sensor lag (the config's set unless ``--sensor-lag-ms``
says it is known), and the healthy closed loop run (ehfdi/harness.py, 20 s, FDI and the
run-time oscillation reaction off, so a limit cycle shows in the measure) with the shipped
gains, the designed gains and the PID baseline on the reference sine; then the designed
gains at every corner of the identified set: spool frequency and damping, sensor lag, x
(datasheet axis) the config's four mass/bulk-modulus/flow-gain corners x the reference and
the fast sine (scripts/arc_margins.py). Prints figures, then JSON.

Usage: ``python scripts/arc_gains.py [--seeds 1 2 3] [--sensor-lag-ms 0] [--margin 1.15] [--jobs N]
[--result NAME | --no-result]``; the figures go to ``results/arc_gains.json``
(ehfdi/results.py).
"""

import argparse
import dataclasses
import itertools
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg

sys.path.insert(0, str(Path(__file__).resolve().parent))
from arc_margins import FAST, LOST_RMS_MM

from ehfdi.campaign.run import OSCILLATION_RMS, oscillation_rms
from ehfdi.evaluation import draw_plant
from ehfdi.harness import run_closed_loop
from ehfdi.results import Figure, add_result_options, result_name, write_result
from ehfdi.scenario import load_scenario
from service.commissioning.controller_gains import (
    GAIN_MARGIN,
    GainDesign,
    LoopSets,
    design_for_valve,
    identified_sets,
)
from service.commissioning.identify import Valve, identify_valve
from service.config import Bounds, ServiceConfig, load_service_config
from service.trajectory import TrajectoryConfig
from sim_node.params import PlantOverrides

#: the datasheet valve (config/plant.yaml ``valve:``)
DATASHEET_VALVE = (628.0, 0.7)
#: the spool's reading: 16384 steps per 100 % stroke (the CiA 408 profile's scaling)
SPOOL_STEPS = 16384
SOURCES = ["service/commissioning/controller_gains.py", "service/commissioning/identify.py",
           "service/arc.py", "service/model.py", "service/pipeline.py", "config/service.yaml",
           "sim_node", "ehfdi/harness.py", "ehfdi/evaluation.py", "scripts/arc_margins.py"]


def figures(results: list[dict[str, Any]]) -> list[Figure]:
    figs = []
    for r in results:
        key = r["axis"].replace(" ", "_")
        figs += [
            Figure(f"{key}.rms_designed_mm", f"tracking RMS, designed gains ({r['axis']} axis)",
                   r["rms_designed_mm"], "mm"),
            Figure(f"{key}.rms_shipped_mm", f"tracking RMS, shipped gains ({r['axis']} axis)",
                   r["rms_shipped_mm"], "mm"),
            Figure(f"{key}.rms_pid_mm", f"tracking RMS, PID baseline ({r['axis']} axis)",
                   r["rms_pid_mm"], "mm"),
            Figure(f"{key}.limit_cycles", f"designed gains: corners with a limit cycle, of "
                   f"{r['corners']} ({r['axis']} axis)", r["limit_cycles"], "corners", "0",
                   r["limit_cycles"] == 0),
            Figure(f"{key}.not_tracking", f"designed gains: corners not tracking "
                   f"({r['axis']} axis)", r["not_tracking"], "corners", "0",
                   r["not_tracking"] == 0),
        ]
    return figs


def spool_reading(omega_rad_per_s: float, damping: float, period_s: float,
                  setpoint: np.ndarray, delay_cycles: int) -> np.ndarray:
    """The spool x_v'' = w^2 (u - x_v) - 2 zeta w x_v' under a held setpoint, exactly
    (matrix exponential), read once per cycle with the profile's quantisation."""
    a = np.array([[0.0, 1.0, 0.0], [-omega_rad_per_s ** 2, -2.0 * damping * omega_rad_per_s,
                                    omega_rad_per_s ** 2], [0.0, 0.0, 0.0]])
    step = scipy.linalg.expm(a * period_s)
    state, out = np.zeros(2), np.zeros(setpoint.size)
    for k in range(setpoint.size):
        out[k] = state[0]
        held = setpoint[k - delay_cycles] if k >= delay_cycles else 0.0
        state = step[:2, :2] @ state + step[:2, 2] * held
    return np.round(out * SPOOL_STEPS) / SPOOL_STEPS


def commissioned_valve(omega_rad_per_s: float, damping: float, period_s: float, seed: int) -> Valve:
    """identify_valve on 10 s of a loop-like setpoint (held 5 ms) and the spool's reading."""
    rng = np.random.default_rng(seed)
    setpoint = np.repeat(rng.normal(0.0, 0.05, 2000), 5)
    valve = identify_valve(period_s, [(setpoint, spool_reading(omega_rad_per_s, damping, period_s,
                                                               setpoint, 1))])
    assert not isinstance(valve, str), valve
    return valve


def with_design(cfg: ServiceConfig, design: GainDesign) -> ServiceConfig:
    return dataclasses.replace(cfg, arc=dataclasses.replace(cfg.arc, **design.partial_config()["arc"]))


def quiet(cfg: ServiceConfig) -> ServiceConfig:
    """FDI and the run-time oscillation reaction off: the loop as designed."""
    return dataclasses.replace(cfg, fdi=dataclasses.replace(cfg.fdi, enabled=False),
                               oscillation=dataclasses.replace(cfg.oscillation, enabled=False))


def one(args: tuple[ServiceConfig, PlantOverrides, TrajectoryConfig]) -> tuple[float, float]:
    """(oscillation above 10 Hz, tracking RMS from 2 s [mm]) of a 20 s healthy run."""
    cfg, plant, trajectory = args
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=20.0, plant=plant,
                             trajectory=trajectory)
    run = run_closed_loop(sc, quiet(cfg))
    return oscillation_rms(run.command[2000:]), run.rms(2.0) * 1e3


def corner_plants(cfg: ServiceConfig, axis: PlantOverrides, sets: LoopSets,
                  mechanical_corners: bool) -> list[PlantOverrides]:
    """The axis at every corner of the identified loop sets (and, for the datasheet axis,
    of the config's mass/bulk-modulus/flow-gain corners, as scripts/arc_margins.py)."""
    m = cfg.model
    kq = m.flow_gain_m3_per_s_sqrt_pa
    mech = [{}] if not mechanical_corners else [
        {"mass_kg": mass, "bulk_modulus_pa": beta, "flow_gain_factor": q / kq.nominal}
        for mass, beta, q in ((m.mass_kg.min, m.bulk_modulus_pa.max, kq.max),
                              (m.mass_kg.max, m.bulk_modulus_pa.min, kq.min),
                              (m.mass_kg.min, m.bulk_modulus_pa.min, kq.min),
                              (m.mass_kg.max, m.bulk_modulus_pa.max, kq.max))]
    w, z, lag = (sets.valve_natural_frequency_rad_per_s, sets.valve_damping_ratio,
                 sets.pressure_sensor_lag_s)
    return [dataclasses.replace(axis, valve_natural_frequency_rad_per_s=wv, valve_damping_ratio=zv,
                                pressure_sensor_lag_s=tau, **extra)
            for wv, zv, tau, extra in itertools.product((w.min, w.max), (z.min, z.max),
                                                        (lag.min, lag.max), mech)]


def axes(seeds: list[int]) -> list[tuple[str, PlantOverrides, int]]:
    """(name, truth, seed of its valve log): the drawn axes have the datasheet valve
    (draw_plant draws the mechanics and hydraulics), each its own commissioning log."""
    out = [("datasheet", PlantOverrides(), 0)]
    return out + [(f"drawn seed {s}", draw_plant(s), s) for s in seeds]


def axis_figures(cfg: ServiceConfig, name: str, axis: PlantOverrides, seed: int,
                 lag: Bounds | None, margin: float, pool: ProcessPoolExecutor) -> dict[str, Any]:
    valve = commissioned_valve(*DATASHEET_VALVE, cfg.runtime.period_s, seed=seed)
    sets = identified_sets(valve, cfg.realism, cfg.runtime.period_s, lag)
    design = design_for_valve(valve, cfg.realism, cfg.model, cfg.arc, cfg.runtime.period_s, lag,
                              margin)
    designed = with_design(cfg, design)
    pid = dataclasses.replace(cfg, controller="pid")
    tracking = list(pool.map(one, [(c, axis, cfg.trajectory) for c in (cfg, designed, pid)]))
    plants = corner_plants(cfg, axis, sets, mechanical_corners=name == "datasheet")
    jobs = [(designed, p, t) for p in plants for t in (cfg.trajectory, FAST)]
    checks = list(pool.map(one, jobs))
    return {"axis": name, "valve_rad_per_s": valve.natural_frequency_rad_per_s.value,
            "valve_sd_rad_per_s": valve.natural_frequency_rad_per_s.sd,
            "valve_damping": valve.damping_ratio.value, "design": design.partial_config()["arc"],
            "reason": design.reason, "scale": design.scale,
            "loop_frequency_rad_per_s": design.loop_frequency_rad_per_s,
            "phase_budget_rad": design.phase_budget_rad, "worst_phase_rad": design.worst_phase_rad,
            "rms_shipped_mm": tracking[0][1], "rms_designed_mm": tracking[1][1],
            "rms_pid_mm": tracking[2][1], "oscillation_designed": tracking[1][0],
            "corners": len(checks),
            "limit_cycles": sum(o > OSCILLATION_RMS for o, _ in checks),
            "not_tracking": sum(r > LOST_RMS_MM for _, r in checks),
            "worst_oscillation": max(o for o, _ in checks),
            "worst_corner_rms_mm": max(r for _, r in checks)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[1, 2, 3])
    ap.add_argument("--sensor-lag-ms", type=float, default=None,
                    help="the pressure transducers' lag, if known (default: the config's set)")
    ap.add_argument("--margin", type=float, default=GAIN_MARGIN,
                    help=f"the gain margin (default {GAIN_MARGIN}; 1: the equal-phase gains)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    add_result_options(ap, "arc_gains")
    a = ap.parse_args()
    t0 = time.perf_counter()
    cfg = load_service_config()
    lag = None if a.sensor_lag_ms is None else Bounds(*(3 * [a.sensor_lag_ms * 1e-3]))
    results = []
    with ProcessPoolExecutor(a.jobs) as pool:
        for name, axis, seed in axes(a.seeds):
            r = axis_figures(cfg, name, axis, seed, lag, a.margin, pool)
            results.append(r)
            d = r["design"]
            print(f"{name:14s} valve {r['valve_rad_per_s']:.1f} rad/s (sd {r['valve_sd_rad_per_s']:.2f})"
                  f" zeta {r['valve_damping']:.3f} -> k1 {d['k1_per_s']:.1f} k2s {d['k2s']:.1f} "
                  f"k3s {d['k3s']:.0f} T_p {d['prediction_horizon_s'] * 1e3:.2f} ms")
            print(f"{'':14s} rms shipped {r['rms_shipped_mm']:.4f} designed {r['rms_designed_mm']:.4f}"
                  f" PID {r['rms_pid_mm']:.4f} mm (PID/ARC {r['rms_pid_mm'] / r['rms_designed_mm']:.2f}x);"
                  f" corners {r['limit_cycles']}/{r['corners']} limit cycle, {r['not_tracking']} not "
                  f"tracking, worst oscillation {r['worst_oscillation']:.3f}, worst rms "
                  f"{r['worst_corner_rms_mm']:.3f} mm", flush=True)
    print(f"{time.perf_counter() - t0:.0f} s")
    out = {"sensor_lag_ms": a.sensor_lag_ms, "margin": a.margin, "axes": results}
    target = result_name(a)
    if target is not None:
        write_result(target, figures(results), script="scripts/arc_gains.py", sources=SOURCES,
                     data={"seeds": a.seeds, **out})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
