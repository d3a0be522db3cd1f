"""The active standstill tests' pairs on seeded axes: each test forced on a healthy run of
the datasheet axis and of axes drawn off it, with the fault of a pair in the plant and a
suspicion of either member; prints one line per case and writes JSON.

    python scripts/active_tests_pairs.py [--seeds N] [--json pairs.json]

``--commissioned-null``: the identified null's tolerance a commissioning writes (2e-3)
instead of the datasheet's 1 %. The figures go to ``results/active_tests_pairs.json``
(``..._commissioned_null`` with that option; ``--result NAME``, ``--no-result``;
ehfdi/results.py).
"""

import argparse
import dataclasses
import json
import logging
import time
from collections import Counter
from pathlib import Path
from typing import Any

from dbc.messages import IsolatedFault as F
from ehfdi.active_test_probe import force_test
from ehfdi.commission import COMMISSIONED_NULL_TOLERANCE
from ehfdi.evaluation import draw_plant
from ehfdi.results import Figure, add_result_options, result_name, write_result
from ehfdi.scenario import load_scenario
from service.config import ServiceConfig, load_service_config
from sim_node.params import PlantOverrides

#: (name, truth as factors of the axis's own value or absolute, the suspicions tried)
CASES: tuple[tuple[str, dict[str, float], tuple[F, ...]], ...] = (
    ("healthy", {}, (F.INTERNAL_LEAKAGE, F.CONTAMINATION_AIR, F.VALVE_GAIN_LOSS,
                     F.POSITION_SENSOR_DRIFT, F.P1_SENSOR_BIAS, F.UNKNOWN)),
    ("internal 1e-12", {"internal_leakage_m3_per_s_pa": 1e-12},
     (F.INTERNAL_LEAKAGE, F.EXTERNAL_LEAKAGE_1, F.POSITION_SENSOR_DRIFT)),
    ("internal 3e-12", {"internal_leakage_m3_per_s_pa": 3e-12},
     (F.INTERNAL_LEAKAGE, F.EXTERNAL_LEAKAGE_1)),
    ("external 1 1e-12", {"external_leakage_1_m3_per_s_pa": 1e-12},
     (F.EXTERNAL_LEAKAGE_1, F.INTERNAL_LEAKAGE)),
    ("external 2 1e-12", {"external_leakage_2_m3_per_s_pa": 1e-12},
     (F.EXTERNAL_LEAKAGE_2, F.INTERNAL_LEAKAGE)),
    ("air beta x0.6", {"bulk_modulus_pa": 0.6}, (F.CONTAMINATION_AIR, F.VALVE_GAIN_LOSS)),
    ("water beta x2", {"bulk_modulus_pa": 2.0}, (F.CONTAMINATION_WATER, F.CONTAMINATION_AIR)),
    ("flow gain x0.6", {"flow_gain_factor": 0.6}, (F.VALVE_GAIN_LOSS, F.CONTAMINATION_AIR)),
)
_FACTORS = {"bulk_modulus_pa": 2.0e8, "flow_gain_factor": 1.0}
SOURCES = ["service/active_tests", "service/pipeline.py", "ehfdi/active_test_probe.py",
           "ehfdi/commission.py", "ehfdi/evaluation.py", "sim_node", "config/service.yaml"]
MOTION_GOAL_MM = 0.5


def figures(rows: list[dict[str, Any]]) -> list[Figure]:
    """How the forced tests ended, per outcome, and their largest motion."""
    outcomes = Counter(r["outcome"] for r in rows)
    healthy = [r for r in rows if r["truth"] == "healthy"]
    motion = max((r["true_motion_mm"] for r in rows), default=0.0)
    figs = [Figure("tests", "tests forced", len(rows), "tests"),
            Figure("true_motion_max_mm", "a test's true axis motion, largest", motion, "mm",
                   f"<= {MOTION_GOAL_MM:g} mm", motion <= MOTION_GOAL_MM),
            Figure("healthy_confirmed", f"tests on a healthy axis that confirmed a fault, of "
                   f"{len(healthy)}", sum(r["outcome"] == "CONFIRMED" for r in healthy), "tests",
                   "0", not any(r["outcome"] == "CONFIRMED" for r in healthy))]
    figs += [Figure(f"outcome.{name.lower()}", f"tests ending {name}", n, "tests")
             for name, n in sorted(outcomes.items())]
    return figs


def _plant(seed: int | None, truth: dict[str, float]) -> PlantOverrides:
    base = draw_plant(seed) if seed is not None else PlantOverrides()
    values = {}
    for key, value in truth.items():
        if key in _FACTORS:
            value *= getattr(base, key) or _FACTORS[key]
        values[key] = value
    return dataclasses.replace(base, **values)


def _config(commissioned_null: bool) -> ServiceConfig:
    cfg = load_service_config(None)
    if not commissioned_null:
        return cfg
    t = cfg.fdi.tests
    return dataclasses.replace(cfg, fdi=dataclasses.replace(cfg.fdi, tests=dataclasses.replace(
        t, null_map=dataclasses.replace(t.null_map, tolerance=COMMISSIONED_NULL_TOLERANCE))))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=2, help="drawn axes besides the datasheet's")
    ap.add_argument("--commissioned-null", action="store_true")
    ap.add_argument("--json", metavar="PATH")
    add_result_options(ap, "active_tests_pairs")
    args = ap.parse_args()
    logging.disable(logging.WARNING)
    cfg = _config(args.commissioned_null)
    scenario = dataclasses.replace(load_scenario("healthy"), duration_s=8.0)
    rows = []
    t0 = time.perf_counter()
    for seed in (None, *range(3, 3 + 4 * args.seeds, 4)):
        for name, truth, suspicions in CASES:
            for suspected in suspicions:
                run = force_test(scenario, cfg, suspected, _plant(seed, truth))
                r = run.report
                assert r is not None
                rows.append({"seed": seed, "truth": name, "suspected": suspected.name,
                             "outcome": r.outcome.name, "verdict": r.verdict.name,
                             "motion_mm": round(r.motion_m * 1e3, 3),
                             "true_motion_mm": round(run.true_motion_m * 1e3, 3),
                             "reason": r.reason})
                print(f"axis {seed!s:4} {name:17s} suspected {suspected.name:22s} -> "
                      f"{r.outcome.name:13s} {r.verdict.name:22s} {r.motion_m * 1e3:.2f} mm",
                      flush=True)
    print(f"{len(rows)} tests in {time.perf_counter() - t0:.1f} s")
    if args.json:
        Path(args.json).write_text(json.dumps({"commissioned_null": args.commissioned_null,
                                               "rows": rows}, indent=1) + "\n")
        print(f"JSON written to {args.json}")
    target = result_name(args)
    if target == "active_tests_pairs" and args.commissioned_null:
        target = "active_tests_pairs_commissioned_null"
    if target is not None:
        write_result(target, figures(rows), script="scripts/active_tests_pairs.py",
                     sources=SOURCES, data={"seeds": args.seeds,
                                            "commissioned_null": args.commissioned_null,
                                            "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
