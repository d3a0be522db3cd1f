#!/usr/bin/env python
"""The ARC's stability over the corners of the service's sets (docs/controller.md, "Margins").

Runs the healthy closed loop (ehfdi/harness.py, 20 s, the service's shipped config unless
``--set`` overrides entries) at every corner of: the spool's natural frequency and damping,
the pressure-sensor lag (``config/service.yaml`` ``realism:``), and the mechanical and
hydraulic corners of mass, bulk modulus and flow gain (``model:``); on the reference sine
and on a fast one (1.5 Hz, its amplitude capped to the valve's speed). Prints per corner the
command's oscillation above 10 Hz (the limit-cycle measure of the campaign,
ehfdi/campaign/run.py) and the tracking RMS, then a summary and JSON.

``--cycle-ms N`` runs the corners on the CiA 408 profile at an N ms SYNC cycle instead
(ehfdi/cia408_loop.py: the service sampling once per cycle, docs/cia408.md "Cycle times").

Usage: ``python scripts/arc_margins.py [--set arc.k1_per_s=60 ...] [--jobs N] [--cycle-ms N]
[--result NAME | --no-result]``; the figures go to ``results/arc_margins.json`` (with
``--cycle-ms N``: ``arc_margins_cia408_Nms``; with ``--set``: no file unless ``--result``
names one, the shipped config's figures are the ones kept; ehfdi/results.py).
"""

import argparse
import dataclasses
import itertools
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from ehfdi.campaign.run import OSCILLATION_RMS, oscillation_rms
from ehfdi.cia408_loop import run_cia408_loop
from ehfdi.harness import run_closed_loop
from ehfdi.results import Figure, add_result_options, result_name, write_result
from ehfdi.scenario import Scenario, load_scenario
from service.config import ServiceConfig, load_service_config
from service.trajectory import TrajectoryConfig
from sim_node.params import PlantOverrides

#: a corner whose tracking RMS passes this does not track at all: 3x the worst corner of
#: the shipped 1 ms design (0.297 mm, docs/controller.md "Margins"); the failures it
#: catches are an axis stopped or run off (6-54 mm measured at a 5 ms cycle), which the
#: oscillation measure does not see (the command is then quiet)
LOST_RMS_MM = 1.0

FAST = TrajectoryConfig(kind="sine", amplitude_m=0.025, frequency_hz=1.5)
SOURCES = ["service/arc.py", "service/model.py", "service/pipeline.py", "service/config.py",
           "config/service.yaml", "sim_node", "ehfdi/harness.py", "ehfdi/cia408_loop.py",
           "ehfdi/campaign/run.py"]


def figures(out: dict[str, Any]) -> list[Figure]:
    where = "DBC profile, 1 ms" if not out["cycle_ms"] else f"CiA 408, {out['cycle_ms']} ms cycle"
    return [
        Figure("limit_cycles", f"corners with a limit cycle, of {out['corners']} ({where})",
               out["limit_cycles"], "corners", "0", out["limit_cycles"] == 0),
        Figure("not_tracking", f"corners not tracking (RMS > {LOST_RMS_MM:g} mm) ({where})",
               out["not_tracking"], "corners", "0", out["not_tracking"] == 0),
        Figure("worst_oscillation", f"worst corner's command oscillation above 10 Hz ({where})",
               out["worst"]["oscillation"], "", f"<= {OSCILLATION_RMS:g}",
               out["worst"]["oscillation"] <= OSCILLATION_RMS),
        Figure("worst_rms_mm", f"worst corner's tracking RMS ({where})",
               max(r["rms_mm"] for r in out["results"]), "mm"),
        Figure("nominal_rms_mm", f"nominal plant, reference sine, tracking RMS ({where})",
               out["nominal_rms_mm"], "mm"),
    ]


def configured(overrides: dict[str, float]) -> ServiceConfig:
    cfg = load_service_config()
    for key, value in overrides.items():
        section, name = key.split(".")
        cfg = dataclasses.replace(cfg, **{section: dataclasses.replace(getattr(cfg, section),
                                                                        **{name: value})})
    return cfg


def corners(cfg: ServiceConfig) -> list[tuple[str, PlantOverrides, TrajectoryConfig]]:
    m, r = cfg.model, cfg.realism
    kq = m.flow_gain_m3_per_s_sqrt_pa
    out = []
    for wv, zv, lag, (mass, beta, q), traj in itertools.product(
            (r.valve_natural_frequency_rad_per_s.min, r.valve_natural_frequency_rad_per_s.max),
            (r.valve_damping_ratio.min, r.valve_damping_ratio.max),
            (r.pressure_sensor_lag_s.min, r.pressure_sensor_lag_s.max),
            ((m.mass_kg.min, m.bulk_modulus_pa.max, kq.max),
             (m.mass_kg.max, m.bulk_modulus_pa.min, kq.min),
             (m.mass_kg.min, m.bulk_modulus_pa.min, kq.min),
             (m.mass_kg.max, m.bulk_modulus_pa.max, kq.max)),
            (cfg.trajectory, FAST)):
        name = (f"spool {wv:.0f}/{zv:.1f} lag {lag * 1e3:.1f} ms m {mass:.0f} beta {beta:.2g} "
                f"kq {q / kq.nominal:.2f} {'fast' if traj is FAST else 'ref'}")
        out.append((name, PlantOverrides(mass_kg=mass, bulk_modulus_pa=beta, flow_gain_factor=q / kq.nominal,
                                         valve_natural_frequency_rad_per_s=wv, valve_damping_ratio=zv,
                                         pressure_sensor_lag_s=lag), traj))
    return out


def _run(sc: Scenario, cfg: ServiceConfig, cycle_ms: int) -> tuple[Any, float]:
    """(command per plant period, tracking RMS from 2 s) of the healthy loop without FDI."""
    no_fdi = dataclasses.replace(cfg, fdi=dataclasses.replace(cfg.fdi, enabled=False))
    if cycle_ms:
        r408 = run_cia408_loop(sc, service=no_fdi, cycle_periods=cycle_ms)
        return r408.command, r408.rms(2.0)
    run = run_closed_loop(sc, no_fdi)
    return run.command, run.rms(2.0)


def one(args: tuple[dict[str, float], int, str, PlantOverrides, TrajectoryConfig]) -> dict[str, Any]:
    overrides, cycle_ms, name, plant, trajectory = args
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=20.0, plant=plant,
                             trajectory=trajectory)
    command, rms = _run(sc, configured(overrides), cycle_ms)
    return {"corner": name, "oscillation": oscillation_rms(command[2000:]), "rms_mm": rms * 1e3}


def nominal(overrides: dict[str, float], cycle_ms: int) -> float:
    sc: Scenario = dataclasses.replace(load_scenario("healthy"), duration_s=20.0)
    return _run(sc, configured(overrides), cycle_ms)[1] * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", nargs="*", default=[], metavar="SECTION.KEY=VALUE",
                    help="service config entries to override (floats)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--cycle-ms", type=int, default=0, metavar="N",
                    help="run on the CiA 408 profile at this SYNC cycle (default: the DBC "
                    "profile's in-process closed loop)")
    add_result_options(ap, "arc_margins")
    a = ap.parse_args()
    if a.cycle_ms < 0:
        ap.error("--cycle-ms must be positive")
    overrides = {k: float(v) for k, v in (s.split("=", 1) for s in a.set)}
    t0 = time.perf_counter()
    cfg = configured(overrides)
    with ProcessPoolExecutor(a.jobs) as pool:
        results = list(pool.map(one, [(overrides, a.cycle_ms, *c) for c in corners(cfg)]))
    worst = max(results, key=lambda r: r["oscillation"])
    unstable = [r for r in results if r["oscillation"] > OSCILLATION_RMS]
    lost = [r for r in results if r["rms_mm"] > LOST_RMS_MM]
    for r in results:
        flag = ("  LIMIT CYCLE" if r["oscillation"] > OSCILLATION_RMS else "") + (
            "  NOT TRACKING" if r["rms_mm"] > LOST_RMS_MM else "")
        print(f"{r['corner']:62s} oscillation {r['oscillation']:.3f}  rms {r['rms_mm']:.3f} mm{flag}")
    rms_nominal = nominal(overrides, a.cycle_ms)
    print(f"{len(unstable)} of {len(results)} corners with a limit cycle, {len(lost)} not "
          f"tracking (RMS > {LOST_RMS_MM} mm); worst oscillation "
          f"{worst['oscillation']:.3f} ({worst['corner']}); nominal plant, reference sine: "
          f"rms {rms_nominal:.4f} mm; {time.perf_counter() - t0:.0f} s")
    out = {"overrides": overrides, "cycle_ms": a.cycle_ms, "corners": len(results),
           "limit_cycles": len(unstable), "not_tracking": len(lost), "worst": worst,
           "nominal_rms_mm": rms_nominal, "results": results}
    target = result_name(a)
    if target == "arc_margins" and overrides:
        target = None  # an experiment's figures are not the shipped config's
    elif target == "arc_margins" and a.cycle_ms:
        target = f"arc_margins_cia408_{a.cycle_ms}ms"
    if target is not None:
        write_result(target, figures(out), script="scripts/arc_margins.py", sources=SOURCES,
                     data=out)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
