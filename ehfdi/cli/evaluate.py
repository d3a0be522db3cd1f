"""``ehfdi evaluate``: Monte Carlo evaluation of detection and isolation, in-process.

Runs every scenario ``--runs`` times with seeded parameter draws inside the service's
uncertainty sets, on a Dask cluster (``--scheduler``, default a local cluster of ``--jobs``
workers: ehfdi/cluster.py), shows progress, writes JSON and a Markdown
table: per scenario and threshold variant (adaptive, fixed worst-case) the detection
rate, detection delay, the detector that raised it, isolation accuracy, identified size
against the truth and false alarms. Both variants run the same detectors; only the ARSR
residuals' thresholds differ, so the "residuals alone" columns (the first alarm of the
variant's residuals) compare the thresholds themselves. With --no-accommodation the loop
does not depend on the decisions and those columns are what the residuals alone would
detect; with accommodation on, a compensation started by another detector can move them.
"""

import argparse
import json
import time
from dataclasses import asdict
from pathlib import Path

from ehfdi.cli.help import HelpFormatter, examples
from ehfdi.cluster import add_cluster_arguments, run_jobs

EXAMPLES = examples(
    "ehfdi evaluate --runs 5 --jobs 2 --json evaluation.json --markdown evaluation.md",
    "ehfdi evaluate --scenarios healthy,L1,C1,S3 --runs 50 --healthy-reference",
    "ehfdi evaluate --scenarios L1 --runs 10 --no-accommodation --duration 10 -v",
    "ehfdi evaluate --axis-profile axis.yaml --plant-seed 7 --runs 20",
)


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser(
        "evaluate",
        help="Monte Carlo evaluation of fault detection and isolation (no bus)",
        description=__doc__, epilog=EXAMPLES,
        formatter_class=HelpFormatter,
    )
    p.add_argument("--scenarios", default="healthy,L1,C1",
                   help="comma-separated scenario names or YAML paths (default healthy,L1,C1)")
    p.add_argument("--runs", type=int, default=20, help="seeded runs per scenario (default 20)")
    p.add_argument("--seed", type=int, default=1, help="first seed (default 1)")
    p.add_argument("--duration", type=float, metavar="S", help="override scenario durations")
    p.add_argument("--magnitude", type=float, help="override the fault size of every scenario")
    p.add_argument("--config", help="service YAML (default config/service.yaml)")
    p.add_argument("--axis-profile", metavar="PROFILE.yaml",
                   help="run the commissioned axis: the profile over the config, and every run "
                   "on the axis it was commissioned on (the datasheet plant, or --plant-seed's)")
    p.add_argument("--plant-seed", type=int, metavar="N",
                   help="with --axis-profile: the plant `ehfdi commission --plant-seed N` drew")
    p.add_argument("--no-accommodation", action="store_true",
                   help="disable the fault-compensating control (for comparison)")
    p.add_argument("--healthy-reference", action="store_true",
                   help="also run each faulty seed healthy, for rms_ratio_to_healthy (2x time)")
    add_cluster_arguments(p)
    p.add_argument("--json", metavar="PATH", help="write the results as JSON")
    p.add_argument("--markdown", metavar="PATH", help="write the table as Markdown")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dbc.config_io import ConfigError
    from ehfdi.evaluation import RunSpec, markdown_table, run_one, summarise
    from ehfdi.scenario import load_scenario

    names = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    if not names or args.runs < 1 or args.jobs < 1:
        raise ConfigError("command line", "--scenarios/--runs/--jobs",
                          "need scenarios, runs >= 1, jobs >= 1")
    labels = [load_scenario(n).name for n in names]  # validates every scenario first
    specs = [RunSpec(n, args.seed + i, args.config, args.duration, args.magnitude,
                     not args.no_accommodation, args.healthy_reference, args.axis_profile,
                     args.plant_seed)
             for n in names for i in range(args.runs)]
    t0 = time.perf_counter()
    fanned = run_jobs(args.scheduler, args.jobs, run_one, specs,
                      label=lambda o: f"{o.scenario} seed {o.seed}", verbose=args.verbose)
    wall = time.perf_counter() - t0
    outcomes = fanned.done()
    if not outcomes:
        print("no run finished")
        return 130 if fanned.interrupted else 1
    summary = summarise(outcomes)
    table = markdown_table(summary)
    print(table, end="")
    print(f"{len(outcomes)} runs in {wall:.1f} s on {fanned.workers} workers"
          + (" (interrupted)" if fanned.interrupted else ""))
    doc = {"scenarios": labels, "runs_per_scenario": args.runs, "wall_s": wall,
           "workers": fanned.workers, "interrupted": fanned.interrupted, "summary": summary,
           "runs": [asdict(o) for o in outcomes]}
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=1) + "\n")
        print(f"JSON written to {args.json}")
    if args.markdown:
        Path(args.markdown).write_text(table)
        print(f"Markdown written to {args.markdown}")
    return 130 if fanned.interrupted else 0
