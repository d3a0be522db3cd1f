#!/usr/bin/env python
"""Isolation against the fault's onset time: does the phase of the reference at the onset
matter? (docs/fdi.md, "Windows straddling a change")

For each onset in ``--from``..``--to`` step ``--step`` [s] the scenario's first fault is
moved there and one seeded run (``ehfdi.evaluation.run_one``: the true plant drawn
inside the service's bounds, the in-process pipeline) runs until ``--after`` seconds past
it. Printed per run: detection delay, what the fault was isolated as and when; then the
share isolated correctly. The last line printed is JSON.

Usage: ``python scripts/onset_sweep.py [--scenario L1] [--from 1.5] [--to 7] [--step 0.25]
[--seeds 1,2] [--jobs N] [--result NAME | --no-result]``; the figures go to
``results/onset_sweep.json`` (ehfdi/results.py).
"""

import argparse
import json
import os
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ehfdi.evaluation import RunSpec, run_one
from ehfdi.results import Figure, add_result_options, result_name, write_result
from ehfdi.scenario import scenario_dir

SOURCES = ["service/fdi", "service/pipeline.py", "ehfdi/evaluation.py", "ehfdi/harness.py",
           "sim_node", "config/service.yaml", "config/scenarios"]


def figures(out: dict[str, Any], start: float, stop: float, step: float) -> list[Figure]:
    rows = out["rows"]
    delays = [r["detection_delay_s"] for r in rows if r["detection_delay_s"] is not None]
    where = f"{out['scenario']}, onsets {start:g}-{stop:g} s every {step:g} s"
    return [
        Figure("isolated_correctly", f"runs isolated correctly, of {out['runs']} ({where})",
               out["correct"], "runs", f"{out['runs']}", out["correct"] == out["runs"]),
        Figure("isolated_correctly_share", f"share isolated correctly ({where})",
               round(100 * out["correct"] / out["runs"], 1) if out["runs"] else None, "%"),
        Figure("detection_delay_max_s", f"detection delay, largest ({where})",
               max(delays, default=None), "s"),
        Figure("undetected", f"runs not detected ({where})", len(rows) - len(delays), "runs"),
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="L1", help="scenario name (default L1)")
    ap.add_argument("--from", dest="start", type=float, default=1.5, help="first onset [s]")
    ap.add_argument("--to", dest="stop", type=float, default=7.0, help="last onset [s]")
    ap.add_argument("--step", type=float, default=0.25, help="onset step [s]")
    ap.add_argument("--after", type=float, default=3.0, help="run this long after the onset [s]")
    ap.add_argument("--seeds", default="1", help="comma-separated seeds (default 1)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    add_result_options(ap, "onset_sweep")
    args = ap.parse_args(argv)
    path = Path(args.scenario)
    if not path.exists():
        path = scenario_dir() / f"{args.scenario}.yaml"
    if not path.exists():
        ap.error(f"no such scenario: {args.scenario}")
    base = yaml.safe_load(path.read_text())
    if not base.get("faults"):
        ap.error(f"scenario {args.scenario} has no fault")
    onsets = np.round(np.arange(args.start, args.stop + 1e-9, args.step), 6)
    seeds = [int(s) for s in args.seeds.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        specs = []
        for onset in onsets:
            sc = dict(base, name=f"{base['name']}@{onset:g}")
            sc["faults"] = [dict(base["faults"][0], onset_s=float(onset)), *base["faults"][1:]]
            path = Path(tmp) / f"{args.scenario}_{onset:g}.yaml"
            path.write_text(yaml.safe_dump(sc))
            specs += [RunSpec(str(path), seed, duration_s=float(onset) + args.after)
                      for seed in seeds]
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            outcomes = list(pool.map(run_one, specs))
    rows = []
    for spec, r in zip(specs, outcomes, strict=True):
        o = r.variants["adaptive"]
        assert r.onset_s is not None
        row = {"onset_s": r.onset_s, "seed": spec.seed, "expected": r.expected,
               "isolated_as": o.isolated_as,
               "detection_delay_s": None if o.detected_s is None else round(o.detected_s - r.onset_s, 3),
               "isolation_delay_s": None if o.isolation_s is None else round(o.isolation_s - r.onset_s, 3)}
        rows.append(row)
        print(f"onset {r.onset_s:5.2f} s seed {spec.seed}: detected after "
              f"{row['detection_delay_s']} s, isolated as {o.isolated_as} after "
              f"{row['isolation_delay_s']} s{'' if o.isolated_as == r.expected else '   WRONG'}")
    correct = sum(r["isolated_as"] == r["expected"] for r in rows)
    print(f"{args.scenario}: {correct}/{len(rows)} isolated correctly")
    out = {"scenario": args.scenario, "runs": len(rows), "correct": correct, "rows": rows}
    target = result_name(args)
    if target is not None:
        write_result(target, figures(out, args.start, args.stop, args.step),
                     script="scripts/onset_sweep.py", sources=SOURCES,
                     data={"from_s": args.start, "to_s": args.stop, "step_s": args.step,
                           "after_s": args.after, "seeds": seeds, **out})
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
