"""``ehfdi`` entry point: dispatch to the subcommand modules.

Each subcommand module has ``add_parser(subparsers)`` and ``run(args) -> int``. Config
errors print one line (file, key, reason) and exit 2; bus errors exit 1.
"""

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from dbc.bus import BusOpenError
from dbc.config_io import ConfigError

#: subcommand -> its module in ehfdi.cli. Only the module of the command given is
#: imported (``ehfdi inject`` need not load the simulator, the service and numba's
#: kernels); ``--help`` or an unknown command imports them all, for the full list.
COMMANDS = {"demo": "demo", "service": "service_cmd", "sim-node": "sim_node_cmd",
            "inject": "inject", "evaluate": "evaluate", "campaign": "campaign", "replay": "replay",
            "report": "report", "export": "export", "identify": "identify",
            "commission": "commission",
            "learn": "learn"}


def _command_in(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv`` (the first word that is not an option)."""
    for arg in argv:
        if not arg.startswith("-"):
            return arg if arg in COMMANDS else None
    return None


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser, with every subcommand (``argv`` naming one: with that one only)."""
    parser = argparse.ArgumentParser(
        prog="ehfdi",
        description="CAN-bus fault detection, isolation and accommodation for "
        "electro-hydraulic servovalve/cylinder axes.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (-v info, -vv debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    chosen = _command_in(argv) if argv is not None else None
    for name, module in COMMANDS.items():
        if chosen is None or name == chosen:
            importlib.import_module(f"ehfdi.cli.{module}").add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    from service.runtime import AxisLogFilter

    for handler in logging.getLogger().handlers:  # several axes: each line names its axis
        if not any(isinstance(f, AxisLogFilter) for f in handler.filters):
            handler.addFilter(AxisLogFilter())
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
