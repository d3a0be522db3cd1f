"""Smallest internal-leakage step each threshold variant detects within 2 s in every run.

Bisection (log scale) over the C_tm step of scenario L1 (onset 8 s), with --runs seeded
Monte Carlo draws per size (sim_node/evaluation.py), both cores. A size counts as detected
when every run detects it after the onset and within --within seconds. Prints the
bracket per variant and, last line, JSON.
"""

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor

from sim_node.evaluation import RunSpec, run_one

ONSET_S = 8.0


def detected_all(pool: ProcessPoolExecutor, variant: str, size: float, runs: int,
                 within: float) -> bool:
    specs = [RunSpec("L1", seed, None, ONSET_S + within + 0.05, size) for seed in range(1, runs + 1)]
    for o in pool.map(run_one, specs):
        d = o.variants[variant].detected_s
        if d is None or d < ONSET_S or d - ONSET_S > within:
            return False
    return True


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--within", type=float, default=2.0, help="detection deadline after onset [s]")
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--low", type=float, default=5e-13, help="healthy upper bound (not a fault)")
    a = ap.parse_args()
    t0 = time.perf_counter()
    out: dict[str, dict[str, float | None]] = {}
    with ProcessPoolExecutor(2) as pool:
        for variant in ("adaptive", "fixed"):
            lo, hi = a.low, 5e-12
            while not detected_all(pool, variant, hi, a.runs, a.within):
                lo, hi = hi, hi * 3.0
                if hi > 3e-10:
                    hi = math.inf
                    break
            if math.isfinite(hi):
                for _ in range(a.iterations):
                    mid = math.sqrt(lo * hi)
                    if detected_all(pool, variant, mid, a.runs, a.within):
                        hi = mid
                    else:
                        lo = mid
            out[variant] = {"smallest_detected_m3_per_s_pa": hi if math.isfinite(hi) else None,
                            "largest_missed_m3_per_s_pa": lo}
            print(f"{variant:8s}: detected in all {a.runs} runs within {a.within:g} s from "
                  f"C_tm = {hi:.3g} (missed at {lo:.3g})", flush=True)
    ratio = None
    ad, fx = out["adaptive"]["smallest_detected_m3_per_s_pa"], out["fixed"]["smallest_detected_m3_per_s_pa"]
    if ad and fx:
        ratio = fx / ad
    print(json.dumps({"runs": a.runs, "within_s": a.within, **out, "fixed_over_adaptive": ratio,
                      "wall_s": time.perf_counter() - t0}))


if __name__ == "__main__":
    main()
