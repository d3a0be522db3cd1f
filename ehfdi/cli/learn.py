"""``ehfdi learn``: the normal behaviour of an axis' residuals from healthy logs, written
into its axis profile (docs/normal_behaviour.md).

Reads the service's samples of one or more healthy MCAP logs of the axis, runs the
service's monitor over them open loop (the commands the logs recorded) with the config
the axis profile gives (config/service.yaml, or --service-config, with the profile's
service section merged over it), learns per residual (P1, P2, velocity) and operating
region the mean and spread of the residuals' block means, and writes the table into the
profile's ``service: {fdi: {normal_behaviour: ...}}`` and the logs into its ``logs``
(--out: into another file). Prints per residual the coverage (the share of the learnt
blocks in regions with enough of them) and the blocks per region. Refuses (exit 2, one
line) logs it cannot read or learn from.

Then ``fdi.variant: learnt`` (in the profile or the config) raises the residual alarms
from the learnt table's CUSUMs at ``fdi.mean_time_between_false_alarms_s``.
"""

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

from ehfdi.cli.help import HelpFormatter, examples

EXAMPLES = examples(
    "ehfdi identify commissioning.mcap --out id.yaml     # the model (then into a profile)",
    "ehfdi learn shift1.mcap shift2.mcap --axis-profile axis3.yaml",
    "ehfdi learn shift1.mcap --axis-profile axis3.yaml --out axis3-learnt.yaml",
    "ehfdi service --axis-profile axis3.yaml              # with fdi.variant: learnt in it",
)


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser(
        "learn",
        help="learn the residuals' normal behaviour from healthy MCAP logs into an axis profile",
        description=__doc__, epilog=EXAMPLES,
        formatter_class=HelpFormatter,
    )
    p.add_argument("logs", nargs="+", metavar="LOG.mcap",
                   help="healthy service logs of the axis (all learnt from together)")
    p.add_argument("--axis-profile", metavar="P", required=True,
                   help="the axis profile whose config the monitor runs with, and where the "
                   "learnt table is written")
    p.add_argument("--out", metavar="P2",
                   help="write the profile with the table here instead of over P")
    p.add_argument("--service-config", metavar="YAML",
                   help="the service config under the profile (default config/service.yaml)")
    p.set_defaults(func=run)


def _error(msg: str) -> int:
    print(f"ehfdi learn: {msg}", file=sys.stderr)
    return 2


def coverage_lines(table: dict[str, Any], min_blocks: int) -> list[str]:
    """Per residual: the coverage and the blocks per region (learnt ones marked)."""
    from service.normal_config import RESIDUALS

    lines = []
    for name in RESIDUALS:
        regions = table["residuals"][name]["regions"]
        total = sum(r["blocks"] for r in regions.values())
        learnt = sum(r["blocks"] for r in regions.values() if r["blocks"] >= min_blocks)
        counts = ", ".join(f"{k}: {r['blocks']}{'' if r['blocks'] >= min_blocks else ' (abstains)'}"
                           for k, r in sorted(regions.items()))
        lines.append(f"{name}: coverage {learnt / total:.0%} of {total} blocks; "
                     f"blocks per region {counts}")
    return lines


def run(args: argparse.Namespace) -> int:
    from ehfdi.axis_profile import load_axis_profile, save_axis_profile, service_config_with
    from ehfdi.cli.identify import read_identification_log
    from service.commissioning.normal import learn_normal_behaviour

    profile = load_axis_profile(args.axis_profile)
    cfg = service_config_with(profile, args.service_config)
    samples = []
    for name in args.logs:
        log = read_identification_log(Path(name))
        if isinstance(log, str):
            return _error(log)
        samples.append(log.samples)
    try:
        table = learn_normal_behaviour(cfg, samples)
    except ValueError as exc:
        return _error(str(exc))
    out = Path(args.out) if args.out else Path(args.axis_profile)
    # a table learnt afresh replaces the earlier one (merged, its old regions would stay)
    fdi = {k: v for k, v in profile.service.get("fdi", {}).items() if k != "normal_behaviour"}
    profile = dataclasses.replace(profile, service={**profile.service, "fdi": fdi})
    save_axis_profile(out, profile.with_service({"fdi": {"normal_behaviour": table}},
                                                tuple(str(x) for x in args.logs)))
    block_s = table["block_samples"] * cfg.runtime.period_s
    print(f"learnt from {len(samples)} log(s), blocks of {block_s:.3f} s; regions abstain "
          f"below {cfg.fdi.normal.min_blocks} blocks")
    for line in coverage_lines(table, cfg.fdi.normal.min_blocks):
        print(line)
    print(f"written into {out}")
    return 0
