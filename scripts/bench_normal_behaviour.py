"""Per-sample cost of the learnt variant: ``Pipeline.step`` compute time [us] (median,
p99) on the healthy scenario in closed loop without a bus (as scripts/bench_service.py,
section 1), for the reported variant adaptive (the default), learnt alone, and the
variants compared side by side without and with the learnt one. The table is learnt first
from a healthy run of the same axis (docs/normal_behaviour.md).

    PYTHONPATH=. python scripts/bench_normal_behaviour.py [--seconds 20] [--result NAME | --no-result]

The figures go to ``results/normal_behaviour_cost.json`` (ehfdi/results.py).
"""

import argparse
import dataclasses
import json
import time

import numpy as np

from ehfdi.harness import run_closed_loop
from ehfdi.results import Figure, add_result_options, result_name, write_result
from ehfdi.scenario import load_scenario
from service.commissioning.normal import learn_normal_behaviour
from service.config import ServiceConfig, load_service_config

SOURCES = ["service/fdi", "service/pipeline.py", "service/commissioning/normal.py",
           "service/normal_config.py", "ehfdi/harness.py"]


def figures(out: dict[str, dict[str, float]], seconds: float) -> list[Figure]:
    figs = []
    for name, r in out.items():
        key = name.replace(" ", "_").replace("+", "_")
        figs += [Figure(f"{key}.median_us", f"Pipeline.step, median ({name}, healthy {seconds:g} s)",
                        r["median_us"], "us"),
                 Figure(f"{key}.p99_us", f"Pipeline.step, p99 ({name})", r["p99_us"], "us")]
    return figs


def timed(cfg: ServiceConfig, seconds: float, seed: int) -> dict[str, float]:
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=seconds, seed=seed)
    run = run_closed_loop(sc, dataclasses.replace(cfg, trajectory=sc.trajectory),
                          step_clock=time.perf_counter_ns)
    assert run.step_ns is not None
    us = run.step_ns[1000:] / 1e3  # past the first second (compilation caches, warm-up)
    return {"median_us": round(float(np.median(us)), 2),
            "p99_us": round(float(np.percentile(us, 99)), 2)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=20.0)
    add_result_options(p, "normal_behaviour_cost")
    a = p.parse_args()
    base = load_service_config()
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=60.0, seed=3)
    learnt = run_closed_loop(sc, dataclasses.replace(base, trajectory=sc.trajectory),
                             service_samples=True)
    assert learnt.samples is not None
    table = learn_normal_behaviour(base, [learnt.samples])

    def fdi(**kw: object) -> ServiceConfig:
        return dataclasses.replace(base, fdi=dataclasses.replace(base.fdi, **kw))  # type: ignore[arg-type]
    cases = {"adaptive": base, "learnt": fdi(variant="learnt", normal_behaviour=table),
             "compare adaptive+fixed": fdi(compare_variants=True),
             "compare adaptive+fixed+learnt": fdi(compare_variants=True, normal_behaviour=table)}
    out = {name: timed(cfg, a.seconds, 1) for name, cfg in cases.items()}
    for name, r in out.items():
        print(f"{name:30s} median {r['median_us']:6.2f} us, p99 {r['p99_us']:6.2f} us")
    target = result_name(a)
    if target is not None:
        write_result(target, figures(out, a.seconds), script="scripts/bench_normal_behaviour.py",
                     sources=SOURCES, data={"seconds": a.seconds, "cases": out})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
