"""``ehfdi`` entry point: dispatch to the subcommand modules.

Each subcommand module has ``add_parser(subparsers)`` and ``run(args) -> int``. Config
errors print one line (file, key, reason) and exit 2; bus errors exit 1.
"""

import argparse
import logging
import sys
from collections.abc import Sequence

from service.bus import BusOpenError
from service.cli import demo, evaluate, export, inject, replay, report, service_cmd, sim_node_cmd
from service.config_io import ConfigError

COMMANDS = (demo, service_cmd, sim_node_cmd, inject, evaluate, replay, report, export)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ehfdi",
        description="CAN-bus fault detection, isolation and accommodation for "
        "electro-hydraulic servovalve/cylinder axes.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (-v info, -vv debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in COMMANDS:
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        code: int = args.func(args)
    except ConfigError as exc:
        print(f"ehfdi: config error: {exc}", file=sys.stderr)
        return 2
    except BusOpenError as exc:
        print(f"ehfdi: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # e.g. a log file that cannot be written
        print(f"ehfdi: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ehfdi: interrupted", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
