"""``ehfdi commission``: commission an axis once and write its axis profile
(docs/commissioning.md, "The workflow").

The service drives the axis over the bus through:
1. the commissioning run: the identification trajectory, then the standstill tests;
2. the identification of the model and its sets from that run's log, the tests' analysis
   (null-flow map, bulk modulus against pressure, decay at null), the controller's gains
   for the identified axis;
3. learning runs of the production trajectory with the identified model, and the normal
   behaviour learnt from their logs (``ehfdi learn``).
The profile (YAML, versioned, naming its logs) is what ``ehfdi service --axis-profile P``
and ``ehfdi demo --axis-profile P`` then run with. A step that cannot pin something says
which test and which parameter, and the config's set is kept for it.

By default the simulated axis is commissioned in-process (``--plant-seed`` draws one off
the datasheet, as the campaign does); ``--on-bus`` and ``ehfdi service``'s bus options
commission the axis on that bus instead (its node must speak the device profile).
"""

import argparse
import dataclasses
import logging
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from ehfdi.cli.choices import PROFILE_NAMES
from ehfdi.cli.help import HelpFormatter, examples

if TYPE_CHECKING:
    from ehfdi.commission import Axis
    from service.config import ServiceConfig
    from sim_node.params import PlantOverrides

EXAMPLES = examples(
    "ehfdi commission --out axis.yaml",
    "ehfdi commission --out axis.yaml --plant-seed 7 --no-supply-sensor --profile cia408",
    "ehfdi commission --out axis.yaml --learn-runs 2 --learn-s 10 --logs runs/axis7",
    "ehfdi commission --out axis.yaml --on-bus --interface socketcan --channel can0",
)


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser(
        "commission", help="commission an axis (identify, standstill tests, learn) and write "
        "its axis profile", description=__doc__, epilog=EXAMPLES,
        formatter_class=HelpFormatter)
    p.add_argument("--out", metavar="PROFILE.yaml", required=True,
                   help="the axis profile to write")
    p.add_argument("--logs", metavar="DIR",
                   help="where the runs' MCAP logs go (default runs/<time>-commission)")
    p.add_argument("--config", metavar="YAML", help="service YAML (default config/service.yaml)")
    p.add_argument("--profile", choices=PROFILE_NAMES,
                   help="device profile (default: the config's device.profile)")
    p.add_argument("--controller", choices=("arc", "pid"),
                   help="the controller of the runs (default: the config's)")
    p.add_argument("--learn-runs", type=int, default=3, metavar="K",
                   help="learning runs of the production trajectory (default 3)")
    p.add_argument("--learn-s", type=float, default=20.0, metavar="S",
                   help="length of each learning run (default 20 s)")
    p.add_argument("--learn-scenario", metavar="NAME",
                   help="the learning runs' trajectory from this scenario (default: the "
                   "config's trajectory)")
    sim = p.add_argument_group("the simulated axis (default)")
    sim.add_argument("--plant-seed", type=int, metavar="N",
                     help="draw the simulated plant off the datasheet from every set of the "
                     "config, as the campaign does (default: the datasheet plant)")
    sim.add_argument("--no-supply-sensor", action="store_true",
                     help="the simulated axis has no supply-pressure transducer")
    p.add_argument("--on-bus", nargs=argparse.REMAINDER, metavar="BUS-OPTION",
                   help="commission the axis on a bus instead: the rest of the line are "
                   "`ehfdi service`'s bus options (e.g. --interface socketcan --channel can0)")
    p.set_defaults(func=run)


def _error(msg: str) -> int:
    print(f"ehfdi commission: {msg}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    from ehfdi.commission import Axis, LiveAxis, SimulatedAxis
    from service.config import load_service_config

    if args.learn_runs < 0 or not args.learn_s > 0:
        return _error("--learn-runs must be >= 0 and --learn-s positive")
    base = load_service_config(args.config)
    if args.profile is not None:
        base = dataclasses.replace(base, device=dataclasses.replace(base.device,
                                                                    profile=args.profile))
    if args.controller is not None:
        base = dataclasses.replace(base, controller=args.controller)
    axis: Axis
    if args.on_bus is not None:
        axis = LiveAxis(tuple(args.on_bus))
    else:
        plant = drawn_plant(args.plant_seed, base)
        axis = SimulatedAxis(plant, not args.no_supply_sensor,
                             description="the simulated axis" + (
                                 f" drawn with seed {args.plant_seed}"
                                 if args.plant_seed is not None else " (datasheet)"))
    log_dir = Path(args.logs) if args.logs else Path("runs") / (
        time.strftime("%Y%m%d-%H%M%S") + "-commission")
    log_dir.mkdir(parents=True, exist_ok=True)
    service_log = logging.getLogger("service")
    level = service_log.level
    if not getattr(args, "verbose", 0):
        # the runs' fault decisions (on the sets commissioning is to replace, accommodation
        # off) are in their logs; printed only with -v
        service_log.setLevel(logging.ERROR)
    try:
        return _commission(args, axis, base, log_dir)
    finally:
        service_log.setLevel(level)


def _commission(args: argparse.Namespace, axis: "Axis", base: "ServiceConfig",
                log_dir: Path) -> int:
    from ehfdi.axis_profile import save_axis_profile
    from ehfdi.commission import Commissioning
    from ehfdi.scenario import load_scenario

    started = time.perf_counter()
    steps = Commissioning(axis, base, log_dir)
    log = steps.commissioning_run()
    refused = steps.identify(log)
    if refused is not None:
        return _error(f"identification refused: {refused}")
    trajectory = load_scenario(args.learn_scenario).trajectory if args.learn_scenario else None
    learn_logs = steps.learning_runs(args.learn_runs, args.learn_s, trajectory)
    if learn_logs:
        refused = steps.learn(learn_logs)
        if refused is not None:
            return _error(f"learning refused: {refused}")
    save_axis_profile(args.out, steps.profile)
    wall = time.perf_counter() - started
    print(f"axis profile written: {args.out} ({wall:.1f} s wall; steps: "
          + ", ".join(f"{k} {v:.1f} s" for k, v in steps.summary().items()) + ")")
    return 0


def drawn_plant(seed: int | None, base: "ServiceConfig") -> "PlantOverrides":
    """The simulated axis: the datasheet plant (None) or the campaign's draw of ``seed``."""
    import numpy as np

    from ehfdi.campaign.draw import draw_plant
    from sim_node.params import PlantOverrides

    if seed is None:
        return PlantOverrides()
    return draw_plant(np.random.default_rng(seed), base)
