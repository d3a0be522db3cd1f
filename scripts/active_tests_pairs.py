"""The active standstill tests' pairs on seeded axes: each test forced on a healthy run of
the datasheet axis and of axes drawn off it, with the fault of a pair in the plant and a
suspicion of either member; prints one line per case and writes JSON.

    python scripts/active_tests_pairs.py [--seeds N] [--json results/active_tests_pairs.json]

``--commissioned-null``: the identified null's tolerance a commissioning writes (2e-3)
instead of the datasheet's 1 %.
"""

import argparse
import dataclasses
import json
import logging
import time
from pathlib import Path

from dbc.messages import IsolatedFault as F
from ehfdi.active_test_probe import force_test
from ehfdi.commission import COMMISSIONED_NULL_TOLERANCE
from ehfdi.evaluation import draw_plant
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
