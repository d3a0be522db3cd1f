"""``ehfdi service --axes FILE``: several axes in one service process (docs/multi_axis.md):
the axes file read and checked against the bus budget, then the service's one run
(``ehfdi/service_run.py``) with every axis."""

import argparse
import dataclasses
import sys

from dbc.config_io import ConfigError
from ehfdi.service_run import serve


def run_axes(args: argparse.Namespace) -> int:
    from ehfdi.axes import load_axes

    if args.cycle_ms is not None and args.cycle_ms < 1:
        raise ConfigError("command line", "--cycle-ms", "must be at least 1 ms")
    cfgs, budgets = load_axes(args.axes, args.cycle_ms / 1e3 if args.cycle_ms else None)
    if args.controller is not None:
        cfgs = [dataclasses.replace(c, controller=args.controller) for c in cfgs]
    if getattr(args, "channel", None) and len(budgets) > 1:
        raise ConfigError("command line", "--channel", "the axes use several buses: give "
                          "each its channel in the axes file")
    for b in budgets:
        print(f"service: {b.describe()}", file=sys.stderr)
    return serve(args, cfgs, several=True)
