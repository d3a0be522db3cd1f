"""``ehfdi campaign``: a randomized campaign over classes of conditions (docs/campaign.md).

Each run draws independently, from its seed: the true plant (every set of the service's
config, realism included), the reference (sine, point-to-point moves or a multi-sine), the
fault (none in 30 % of the runs; else one of ten classes with a log-uniform size, step or
ramp, any onset, cleared in a fifth, a second fault of another class in a tenth) and bus
trouble in a fifth. Runs on all cores with progress; writes JSON and a Markdown table with
the goals (false alarms, limit cycles, isolation accuracy, delays, second faults,
accommodation harm, detectability floor).
"""

import argparse
import json
import logging
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from functools import partial
from pathlib import Path

from dbc.config_io import ConfigError
from ehfdi.campaign.report import markdown, summarise
from ehfdi.campaign.run import RunOutcome, run_one


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser("campaign", help="randomized campaign over classes of conditions (no bus "
                       "unless drawn)", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=200, help="runs (default 200)")
    p.add_argument("--seed", type=int, default=1, help="first seed (default 1)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    p.add_argument("--config", help="service YAML (default config/service.yaml)")
    p.add_argument("--json", metavar="PATH", help="write every run and the summary as JSON")
    p.add_argument("--markdown", metavar="PATH", help="write the tables as Markdown")
    p.add_argument("--no-supply-sensor", action="store_true",
                   help="every run without a supply pressure transducer (no SUPPLY_DATA: the "
                   "service bounds the supply by its set)")
    p.add_argument("--verbose", action="store_true",
                   help="show the service's warnings from every run (default: errors only)")
    p.set_defaults(func=run)


def _quiet_worker(verbose: bool) -> None:
    """Worker start: the service's per-run warnings (every detection, every safe stop) are
    what the report summarises; shown only with --verbose."""
    if not verbose:
        logging.getLogger().setLevel(logging.ERROR)


def run(args: argparse.Namespace) -> int:
    if args.runs < 1 or args.jobs < 1:
        raise ConfigError("command line", "--runs/--jobs", "need runs >= 1 and jobs >= 1")
    seeds = range(args.seed, args.seed + args.runs)
    t0 = time.perf_counter()
    outcomes: list[RunOutcome] = []
    job = partial(run_one, config_path=args.config, supply_sensor=not args.no_supply_sensor)
    pool = ProcessPoolExecutor(args.jobs, initializer=_quiet_worker, initargs=(args.verbose,))
    interrupted = False
    try:
        for k, o in enumerate(pool.map(job, seeds, chunksize=1), 1):
            outcomes.append(o)
            print(f"\r[{k}/{args.runs}] seed {o.seed} {time.perf_counter() - t0:7.1f} s",
                  end="", file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        interrupted = True
        print(f"\ninterrupted: summarising the {len(outcomes)} runs that finished",
              file=sys.stderr)
    finally:
        pool.shutdown(wait=not interrupted, cancel_futures=True)
    wall = time.perf_counter() - t0
    print(file=sys.stderr)
    if not outcomes:
        print("no run finished", file=sys.stderr)
        return 130 if interrupted else 1
    summary = summarise(outcomes)
    table = markdown(summary)
    print(table, end="")
    print(f"{len(outcomes)} runs in {wall:.1f} s on {args.jobs} workers")
    if args.json:
        doc = {"seeds": [args.seed, args.seed + args.runs - 1], "wall_s": wall, "jobs": args.jobs,
               "supply_sensor": not args.no_supply_sensor, "interrupted": interrupted,
               "summary": summary, "runs": [asdict(o) for o in outcomes]}
        Path(args.json).write_text(json.dumps(doc, indent=1) + "\n")
        print(f"JSON written to {args.json}")
    if args.markdown:
        Path(args.markdown).write_text(table)
        print(f"Markdown written to {args.markdown}")
    return 130 if interrupted else 0
