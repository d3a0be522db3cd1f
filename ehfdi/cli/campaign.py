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
from typing import TYPE_CHECKING

from ehfdi.cli.help import HelpFormatter, examples
from ehfdi.cluster import add_cluster_arguments, run_jobs
from ehfdi.results import Figure, write_result

if TYPE_CHECKING:
    from ehfdi.campaign.commissioned import AxisOutcome
    from ehfdi.campaign.run import RunOutcome

#: the code a campaign's figures measure (the staleness check of tests/test_results_files.py)
CAMPAIGN_SOURCES = ("ehfdi/campaign", "ehfdi/harness.py", "ehfdi/frame_loop.py", "service/fdi",
                    "service/accommodation", "service/pipeline.py", "service/config.py",
                    "config/service.yaml", "sim_node")
COMMISSIONED_SOURCES = (*CAMPAIGN_SOURCES, "service/commissioning", "service/active_tests",
                        "ehfdi/commission.py", "ehfdi/axis_profile.py")


def _write_result(name: str, figures: list[Figure], sources: tuple[str, ...],
                  doc: dict[str, object], command: list[str]) -> None:
    """``--result NAME``: the campaign's figures in results/NAME.json, the summary as data."""
    data = {k: v for k, v in doc.items() if k not in ("runs", "outcomes")}
    data["command"] = "ehfdi " + " ".join(command)
    write_result(name, figures, script="ehfdi/cli/campaign.py", sources=list(sources), data=data)


EXAMPLES = examples(
    "ehfdi campaign --runs 20 --jobs 2 --json campaign.json --markdown campaign.md",
    "ehfdi campaign --runs 2 --seed 7 --no-supply-sensor -v   # with Dask's and the runs' logs",
    "ehfdi campaign --commissioned --runs 4 --learn-runs 2 --runs-per-axis 2 --variants learnt",
    "ehfdi campaign --runs 2000 --scheduler tcp://127.0.0.1:8786",
)


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser("campaign", help="randomized campaign over classes of conditions (no bus "
                       "unless drawn)", description=__doc__, epilog=EXAMPLES,
                       formatter_class=HelpFormatter)
    p.add_argument("--runs", type=int, default=200, help="runs (default 200)")
    p.add_argument("--seed", type=int, default=1, help="first seed (default 1)")
    p.add_argument("--config", help="service YAML (default config/service.yaml)")
    add_cluster_arguments(p, verbose_help="show the service's warnings from every run and "
                          "Dask's scheduler and worker logs (-vv: debug; default: the runs' "
                          "errors and Dask's warnings only)")
    p.add_argument("--json", metavar="PATH", help="write every run and the summary as JSON")
    p.add_argument("--markdown", metavar="PATH", help="write the tables as Markdown")
    p.add_argument("--result", metavar="NAME",
                   help="also write the goal figures and the summary to results/NAME.json "
                   "(the result file docs/results.md is rendered from: ehfdi/results.py)")
    p.add_argument("--no-supply-sensor", action="store_true",
                   help="every run without a supply pressure transducer (no SUPPLY_DATA: the "
                   "service bounds the supply by its set)")
    com = p.add_argument_group(
        "commissioned axes (--commissioned): each drawn axis commissioned, its normal behaviour "
        "learnt from runs of its own, then judged on runs not used for learning, with both "
        "threshold variants and both supply modes (docs/campaign.md)")
    com.add_argument("--commissioned", action="store_true",
                     help="the campaign as a user meets it; --runs is then the number of axes")
    com.add_argument("--learn-runs", type=int, default=3, metavar="K",
                     help="healthy learning runs per axis (default 3)")
    com.add_argument("--runs-per-axis", type=int, default=4, metavar="M",
                     help="judged runs per axis and variant (default 4)")
    com.add_argument("--supply-modes", choices=("both", "measured", "none"), default="both",
                     help="supply transducer on every axis, on none, or each axis in both "
                     "modes (default both; --no-supply-sensor is 'none')")
    com.add_argument("--test-modes", default="seed", metavar="M[,M...]",
                     help="how the judged runs decide and act, each measured: seed (no active "
                     "tests, every isolation acted on), never (no tests, confirmed isolations "
                     "only), on_detection, at_dwell (active standstill tests); default seed")
    com.add_argument("--variants", default="adaptive,learnt", metavar="V[,V...]",
                     help="threshold variants judged (default adaptive,learnt)")
    p.set_defaults(func=run)


def _run(seed: int, config_path: str | None, supply_sensor: bool,
         verbose: bool) -> "RunOutcome":
    """One run on a worker. The service's per-run warnings (every detection, every safe
    stop) are what the report summarises; shown only with --verbose."""
    from ehfdi.campaign.run import run_one

    if not verbose:
        logging.getLogger().setLevel(logging.ERROR)
    return run_one(seed, config_path=config_path, supply_sensor=supply_sensor)


def run(args: argparse.Namespace) -> int:
    from dbc.config_io import ConfigError
    from ehfdi.campaign.report import campaign_figures, markdown, summarise

    if args.runs < 1 or args.jobs < 1:
        raise ConfigError("command line", "--runs/--jobs", "need runs >= 1 and jobs >= 1")
    if args.commissioned:
        return _commissioned(args)
    seeds = range(args.seed, args.seed + args.runs)
    t0 = time.perf_counter()
    job = partial(_run, config_path=args.config, supply_sensor=not args.no_supply_sensor,
                  verbose=bool(args.verbose))
    fanned = run_jobs(args.scheduler, args.jobs, job, list(seeds),
                      label=lambda o: f"seed {o.seed}", verbose=args.verbose)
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
    doc = {"seeds": [args.seed, args.seed + args.runs - 1], "wall_s": wall,
           "workers": fanned.workers, "supply_sensor": not args.no_supply_sensor,
           "interrupted": interrupted, "summary": summary}
    if args.json:
        full = {**doc, "runs": [asdict(o) for o in outcomes]}
        Path(args.json).write_text(json.dumps(full, indent=1) + "\n")
        print(f"JSON written to {args.json}")
    if args.result:
        _write_result(args.result, campaign_figures(summary), CAMPAIGN_SOURCES, doc,
                      sys.argv[1:])
    if args.markdown:
        Path(args.markdown).write_text(table)
        print(f"Markdown written to {args.markdown}")
    return 130 if interrupted else 0


def _axis(job: tuple[int, bool], config_path: str | None, learn_runs: int, runs_per_axis: int,
          verbose: bool, variants: tuple[str, ...] = ("adaptive", "learnt"),
          modes: tuple[str, ...] = ("seed",)) -> "AxisOutcome":
    from ehfdi.campaign.commissioned import run_axis

    if not verbose:
        logging.getLogger().setLevel(logging.ERROR)
    return run_axis(job[0], config_path, job[1], learn_runs, runs_per_axis, variants, modes)


def _choices(text: str, allowed: tuple[str, ...], option: str) -> tuple[str, ...]:
    from dbc.config_io import ConfigError

    chosen = tuple(x.strip() for x in text.split(",") if x.strip())
    bad = [x for x in chosen if x not in allowed]
    if bad or not chosen:
        raise ConfigError("command line", option,
                          f"{', '.join(bad) or 'none given'}: choose from {', '.join(allowed)}")
    return chosen


def _commissioned(args: argparse.Namespace) -> int:
    from dbc.config_io import ConfigError
    from ehfdi.campaign.commissioned import (
        TEST_MODES,
        VARIANTS,
        commissioned_figures,
        summarise_axes,
    )
    from ehfdi.campaign.commissioned import markdown as commissioned_markdown

    if args.learn_runs < 1 or args.runs_per_axis < 1:
        raise ConfigError("command line", "--learn-runs/--runs-per-axis", "need at least 1")
    modes = {"both": (True, False), "measured": (True,), "none": (False,)}[
        "none" if args.no_supply_sensor else args.supply_modes]
    jobs = [(seed, supply) for seed in range(args.seed, args.seed + args.runs) for supply in modes]
    t0 = time.perf_counter()
    modes_judged = _choices(args.test_modes, TEST_MODES, "--test-modes")
    variants = _choices(args.variants, VARIANTS, "--variants")
    job = partial(_axis, config_path=args.config, learn_runs=args.learn_runs,
                  runs_per_axis=args.runs_per_axis, verbose=bool(args.verbose),
                  variants=variants, modes=modes_judged)
    fanned = run_jobs(args.scheduler, args.jobs, job, jobs,
                      label=lambda o: f"axis {o.axis_seed}"
                      + ("" if o.supply_sensor else " (no supply sensor)"), verbose=args.verbose)
    wall = time.perf_counter() - t0
    axes = fanned.done()
    if not axes:
        print("no axis finished", file=sys.stderr)
        return 130 if fanned.interrupted else 1
    summary = summarise_axes(axes)
    table = commissioned_markdown(summary)
    print(table, end="")
    print(f"{len(axes)} axis commissionings in {wall:.1f} s on {fanned.workers} workers")
    doc = {"commissioned": True, "axes": [args.seed, args.seed + args.runs - 1],
           "learn_runs": args.learn_runs, "runs_per_axis": args.runs_per_axis,
           "test_modes": list(modes_judged), "variants": list(variants),
           "wall_s": wall, "workers": fanned.workers, "interrupted": fanned.interrupted,
           "summary": summary}
    if args.json:
        full = {**doc, "outcomes": [asdict(a) for a in axes]}
        Path(args.json).write_text(json.dumps(full, indent=1, default=str) + "\n")
        print(f"JSON written to {args.json}")
    if args.result:
        _write_result(args.result, commissioned_figures(summary), COMMISSIONED_SOURCES, doc,
                      sys.argv[1:])
    if args.markdown:
        Path(args.markdown).write_text(table)
        print(f"Markdown written to {args.markdown}")
    return 130 if fanned.interrupted else 0
