"""Monte Carlo over healthy runs: the simulator's true parameters drawn inside the
service's uncertainty sets (docs/reference_plant.md), seeded; the ARC in the loop in-process.

Draws per run (uniform): m in [30, 60] kg, beta_e in [1.4e8, 2.8e8] Pa, k_q x [0.9, 1.1],
C_tm in [0, 5e-13], b in [20, 100] N s/m, and the disturbance/noise seed. Reports per run
the tracking RMS over 2-20 s, max |e|, whether the estimates stayed in their bounds, and
whether the run was stable (finite, |e| < 5 mm). Uses both cores; last line JSON; the
figures go to ``results/monte_carlo_healthy.json`` (``--result NAME``, ``--no-result``;
ehfdi/results.py; a ``--controller pid`` run to ``monte_carlo_healthy_pid``).
"""

import argparse
import dataclasses
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from ehfdi.evaluation import draw_plant
from ehfdi.harness import run_closed_loop
from ehfdi.results import Figure, add_result_options, result_name, write_result
from ehfdi.scenario import load_scenario
from service.config import load_service_config
from service.model import ScaledModel

SOURCES = ["service/arc.py", "service/pid.py", "service/model.py", "service/pipeline.py",
           "service/velocity.py", "service/trajectory.py", "sim_node", "ehfdi/evaluation.py",
           "ehfdi/harness.py", "config/service.yaml", "config/plant.yaml"]


def figures(summary: dict[str, Any]) -> list[Figure]:
    where = f"{summary['controller']}, {summary['runs']} drawn plants, {summary['duration_s']:g} s"
    bound_mm = summary["rms_bound_m"] * 1e3
    return [
        Figure("all_stable", f"every run stable ({where})", summary["all_stable"], "", "all",
               summary["all_stable"]),
        Figure("rms_median_mm", f"tracking RMS 2 s..end, median ({where})",
               round(summary["rms_median_m"] * 1e3, 4), "mm"),
        Figure("rms_max_mm", f"tracking RMS, worst run ({where})",
               round(summary["rms_max_m"] * 1e3, 4), "mm", f"<= {bound_mm:g} mm",
               summary["all_within_rms_bound"]),
        Figure("max_abs_error_mm", f"largest |e| ({where})",
               round(summary["max_abs_error_m"] * 1e3, 4), "mm"),
        Figure("estimates_in_bounds", f"every estimate stayed in its bounds ({where})",
               summary["all_estimates_in_bounds"], "", "all", summary["all_estimates_in_bounds"]),
    ]


def one(args: tuple[int, str, float]) -> dict[str, object]:
    seed, controller, duration = args
    cfg = load_service_config()
    cfg = dataclasses.replace(cfg, controller=controller)  # type: ignore[arg-type]
    over = draw_plant(seed)
    sc = dataclasses.replace(load_scenario("healthy"), seed=seed, plant=over, duration_s=duration)
    run = run_closed_loop(sc, cfg)
    model = ScaledModel(cfg.model, cfg.arc.pressure_scale_pa)
    th = run.theta_hat
    in_bounds = bool(np.all(th >= model.theta.lower) and np.all(th <= model.theta.upper))
    rms = run.rms(2.0)
    mx = run.max_abs(2.0)
    return {
        "seed": seed, "draw": dataclasses.asdict(over), "rms_m": rms, "max_m": mx,
        "estimates_in_bounds": in_bounds,
        "stable": bool(math.isfinite(rms) and mx < 5e-3),
        "theta_final": [float(x) for x in th[-1]],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--controller", choices=("arc", "pid"), default="arc")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--rms-bound-m", type=float, default=0.5e-3)
    add_result_options(ap, "monte_carlo_healthy")
    a = ap.parse_args()
    if a.controller != "arc" and a.result == "monte_carlo_healthy":
        a.result = f"monte_carlo_healthy_{a.controller}"
    t0 = time.perf_counter()
    results = []
    with ProcessPoolExecutor(2) as pool:
        jobs = [(s, a.controller, a.duration) for s in range(1, a.runs + 1)]
        for i, r in enumerate(pool.map(one, jobs), 1):
            results.append(r)
            print(f"[{i}/{a.runs}] seed {r['seed']}: rms {float(r['rms_m']) * 1e3:.4f} mm, "  # type: ignore[arg-type]
                  f"max {float(r['max_m']) * 1e3:.4f} mm, in bounds {r['estimates_in_bounds']}, "  # type: ignore[arg-type]
                  f"m={r['draw']['mass_kg']:.1f} beta={r['draw']['bulk_modulus_pa']:.3g}",  # type: ignore[index]
                  file=sys.stderr, flush=True)
    rms = np.array([float(r["rms_m"]) for r in results])  # type: ignore[arg-type]
    summary = {
        "controller": a.controller, "runs": a.runs, "duration_s": a.duration,
        "all_stable": all(bool(r["stable"]) for r in results),
        "all_within_rms_bound": bool(np.all(rms <= a.rms_bound_m)),
        "rms_bound_m": a.rms_bound_m,
        "all_estimates_in_bounds": all(bool(r["estimates_in_bounds"]) for r in results),
        "rms_median_m": float(np.median(rms)), "rms_max_m": float(rms.max()),
        "max_abs_error_m": max(float(r["max_m"]) for r in results),  # type: ignore[arg-type]
        "wall_s": time.perf_counter() - t0, "results": results,
    }
    print(f"{a.controller}: {a.runs} runs, all stable {summary['all_stable']}, "
          f"RMS median {summary['rms_median_m'] * 1e3:.4f} mm, max {summary['rms_max_m'] * 1e3:.4f} mm "
          f"(bound {a.rms_bound_m * 1e3:g} mm), estimates in bounds {summary['all_estimates_in_bounds']}, "
          f"{summary['wall_s']:.0f} s")
    target = result_name(a)
    if target is not None:
        write_result(target, figures(summary), script="scripts/monte_carlo_healthy.py",
                     sources=SOURCES, data=summary)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
