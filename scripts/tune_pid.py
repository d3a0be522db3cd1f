"""Tune the PID + velocity feed-forward baseline on the healthy reference run.

Coordinate search (both cores) over kp, ki, kd, kff minimising the tracking RMS over
2-20 s of the in-process closed loop (ehfdi/harness.py), stable runs only (no
saturation episodes, |e| < 10 mm). Prints every improvement and, last line, JSON with the
best gains: copy them into config/service.yaml's pid section.
"""

import argparse
import dataclasses
import json
import math
from concurrent.futures import ProcessPoolExecutor

from ehfdi.harness import run_closed_loop
from ehfdi.scenario import load_scenario
from service.config import PidConfig, ServiceConfig, load_service_config

PARAMS = ("kp_per_m", "ki_per_m_s", "kd_s_per_m", "kff_s_per_m")


def evaluate(args: tuple[ServiceConfig, PidConfig, float]) -> float:
    cfg, pid, duration = args
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=duration)
    run = run_closed_loop(sc, dataclasses.replace(cfg, controller="pid", pid=pid))
    if run.max_abs(2.0) > 0.01 or not math.isfinite(run.rms(2.0)):
        return math.inf
    return run.rms(2.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=12.0, help="simulated seconds per run")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--step", type=float, default=0.5, help="initial relative step")
    a = ap.parse_args()
    cfg = load_service_config()
    best = cfg.pid  # start from the configured gains
    with ProcessPoolExecutor(2) as pool:
        best_rms = evaluate((cfg, best, a.duration))
        print(f"start rms {best_rms * 1e3:.4f} mm {best}", flush=True)
        step = a.step
        for rnd in range(a.rounds):
            for name in PARAMS:
                cur = getattr(best, name)
                base = cur if cur > 0 else {"ki_per_m_s": 50.0, "kd_s_per_m": 0.2}.get(name, 1.0)
                cands = [dataclasses.replace(best, **{name: base * f})
                         for f in (1 - step, 1 + step, 1 + 2 * step, 1 + 4 * step)]
                if cur > 0:
                    cands.append(dataclasses.replace(best, **{name: 0.0}))
                results = list(pool.map(evaluate, [(cfg, c, a.duration) for c in cands]))
                for c, r in zip(cands, results, strict=True):
                    if r < best_rms:
                        best, best_rms = c, r
                        print(f"round {rnd} {name}: rms {r * 1e3:.4f} mm {c}", flush=True)
            step *= 0.6
    final = evaluate((cfg, best, 20.0))
    print(f"best on 20 s: rms {final * 1e3:.4f} mm")
    print(json.dumps({"rms_m": final, **{p: getattr(best, p) for p in PARAMS}}))


if __name__ == "__main__":
    main()
