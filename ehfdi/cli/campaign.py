"""``ehfdi campaign``: a randomized campaign over classes of conditions (docs/campaign.md).

Each run draws independently, from its seed: the true plant (every set of the service's
config, realism included), the reference (sine, point-to-point moves or a multi-sine), the
fault (none in 30 % of the runs; else one of the fault catalogue's classes with a log-uniform
size, step or ramp, any onset, cleared in a fifth, a second fault of another class in a tenth) and bus
trouble in a fifth. Runs on a Dask cluster (``--scheduler``, default a local cluster of
``--jobs`` workers: ehfdi/cluster.py) with progress; writes JSON and a Markdown table with
the goals (false alarms, limit cycles, isolation accuracy, delays, second faults,
accommodation harm, detectability floor).
"""

import argparse
import json
import logging
import sys
import time
from dataclasses import asdict
from functools import partial
from pathlib import Path

from dbc.config_io import ConfigError
from ehfdi.campaign.report import markdown, summarise
from ehfdi.campaign.run import RunOutcome, run_one
from ehfdi.cluster import add_cluster_arguments, run_jobs


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser("campaign", help="randomized campaign over classes of conditions (no bus "
                       "unless drawn)", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=200, help="runs (default 200)")
    p.add_argument("--seed", type=int, default=1, help="first seed (default 1)")
    p.add_argument("--config", help="service YAML (default config/service.yaml)")
    add_cluster_arguments(p)
    p.add_argument("--json", metavar="PATH", help="write every run and the summary as JSON")
    p.add_argument("--markdown", metavar="PATH", help="write the tables as Markdown")
    p.add_argument("--no-supply-sensor", action="store_true",
                   help="every run without a supply pressure transducer (no SUPPLY_DATA: the "
                   "service bounds the supply by its set)")
    p.add_argument("--verbose", action="store_true",
                   help="show the service's warnings from every run (default: errors only)")
    p.set_defaults(func=run)


def _run(seed: int, config_path: str | None, supply_sensor: bool, verbose: bool) -> RunOutcome:
    """One run on a worker. The service's per-run warnings (every detection, every safe
    stop) are what the report summarises; shown only with --verbose."""
    if not verbose:
        logging.getLogger().setLevel(logging.ERROR)
    return run_one(seed, config_path=config_path, supply_sensor=supply_sensor)


def run(args: argparse.Namespace) -> int:
    if args.runs < 1 or args.jobs < 1:
        raise ConfigError("command line", "--runs/--jobs", "need runs >= 1 and jobs >= 1")
    seeds = range(args.seed, args.seed + args.runs)
    t0 = time.perf_counter()
    job = partial(_run, config_path=args.config, supply_sensor=not args.no_supply_sensor,
                  verbose=args.verbose)
    fanned = run_jobs(args.scheduler, args.jobs, job, list(seeds),
                      label=lambda o: f"seed {o.seed}")
    wall = time.perf_counter() - t0
    outcomes: list[RunOutcome] = fanned.done()
    interrupted = fanned.interrupted
    if not outcomes:
        print("no run finished", file=sys.stderr)
        return 130 if interrupted else 1
    summary = summarise(outcomes)
    table = markdown(summary)
    print(table, end="")
    print(f"{len(outcomes)} runs in {wall:.1f} s on {fanned.workers} workers")
    if args.json:
        doc = {"seeds": [args.seed, args.seed + args.runs - 1], "wall_s": wall, "workers": fanned.workers,
               "supply_sensor": not args.no_supply_sensor, "interrupted": interrupted,
               "summary": summary, "runs": [asdict(o) for o in outcomes]}
        Path(args.json).write_text(json.dumps(doc, indent=1) + "\n")
        print(f"JSON written to {args.json}")
    if args.markdown:
        Path(args.markdown).write_text(table)
        print(f"Markdown written to {args.markdown}")
    return 130 if interrupted else 0
