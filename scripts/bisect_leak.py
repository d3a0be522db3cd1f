"""Smallest internal-leakage step each threshold variant detects within 2 s in every run.

Bisection (log scale) over the C_tm step of scenario L1 (onset 8 s), with --runs seeded
Monte Carlo draws per size (ehfdi/evaluation.py), both cores. A size counts as detected
when every run detects it after the onset and within --within seconds. Two detectors per
variant: ``monitor`` (the whole monitor: residuals, batch-LS component test and sensor
checks, identical in both variants but for the residuals' thresholds) and ``residuals``
(the variant's ARSR residuals alone: the thresholds compared on their own). Prints the
bracket per variant and detector and, last line, JSON.
"""

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor

from ehfdi.evaluation import RunSpec, run_one

ONSET_S = 8.0


DETECTORS = ("monitor", "residuals")


def detected_all(pool: ProcessPoolExecutor, variant: str, detector: str, size: float, runs: int,
                 within: float) -> bool:
    # the residuals alone: with accommodation off the loop does not depend on the decisions,
    # so the first residual alarm is what the residuals would detect without the other
    # detectors (with it on, a compensation switched on by the component test could itself
    # move a residual)
    specs = [RunSpec("L1", seed, None, ONSET_S + within + 0.05, size,
                     accommodation=detector == "monitor") for seed in range(1, runs + 1)]
    for o in pool.map(run_one, specs):
        v = o.variants[variant]
        d = v.detected_s if detector == "monitor" else v.residual_alarm_s
        if d is None or d < ONSET_S or d - ONSET_S > within:
            return False
    return True


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--within", type=float, default=2.0, help="detection deadline after onset [s]")
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--low", type=float, default=5e-13, help="healthy upper bound (not a fault)")
    ap.add_argument("--high", type=float, default=3e-10,
                    help="give up above this C_tm [m^3/(s Pa)] (3e-10 passes 63 L/min at "
                    "3.5 MPa, 6x the rated flow)")
    a = ap.parse_args()
    t0 = time.perf_counter()
    out: dict[str, dict[str, float | None]] = {}
    with ProcessPoolExecutor(2) as pool:
        for detector in DETECTORS:
            for variant in ("adaptive", "fixed"):
                lo, hi = a.low, 5e-12
                while not detected_all(pool, variant, detector, hi, a.runs, a.within):
                    lo, hi = hi, hi * 3.0
                    if hi > a.high:
                        hi = math.inf
                        break
                if math.isfinite(hi):
                    for _ in range(a.iterations):
                        mid = math.sqrt(lo * hi)
                        if detected_all(pool, variant, detector, mid, a.runs, a.within):
                            hi = mid
                        else:
                            lo = mid
                out[f"{detector}/{variant}"] = {
                    "smallest_detected_m3_per_s_pa": hi if math.isfinite(hi) else None,
                    "largest_missed_m3_per_s_pa": lo}
                found = f"from C_tm = {hi:.3g}" if math.isfinite(hi) else f"never up to {a.high:.3g}"
                print(f"{detector:9s} {variant:8s}: detected in all {a.runs} runs within "
                      f"{a.within:g} s {found} (missed at {lo:.3g})", flush=True)
    ratios = {}
    for detector in DETECTORS:
        ad = out[f"{detector}/adaptive"]["smallest_detected_m3_per_s_pa"]
        fx = out[f"{detector}/fixed"]["smallest_detected_m3_per_s_pa"]
        ratios[detector] = fx / ad if ad and fx else None
    print(json.dumps({"runs": a.runs, "within_s": a.within, **out, "fixed_over_adaptive": ratios,
                      "wall_s": time.perf_counter() - t0}))


if __name__ == "__main__":
    main()
