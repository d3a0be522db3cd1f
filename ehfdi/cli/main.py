"""``ehfdi`` entry point: dispatch to the subcommand modules.

Each subcommand module has ``add_parser(subparsers)`` and ``run(args) -> int``. Config
errors print one line (file, key, reason) and exit 2; bus errors exit 1.

Building the parser imports nothing heavy (no numpy, numba, python-can, Dask, ...: the
test is tests/ehfdi/test_cli_help.py), so that ``--help`` and ``--version`` answer at
once: a subcommand module imports what its command needs in its ``run``, and what its
options offer comes from light modules (``ehfdi/cli/choices.py``, ``dbc/bus_options.py``).
"""

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ehfdi.cli.help import HelpFormatter, examples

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


PYPROJECT = Path(__file__).resolve().parents[2] / "pyproject.toml"

EXAMPLES = examples(
    "ehfdi demo --scenario L1                  # a fault end to end, in one process",
    "ehfdi campaign --runs 20 --jobs 2         # a randomized campaign on a local Dask cluster",
    "ehfdi service -i socketcan -c can0 --record run.mcap",
    "ehfdi report run.mcap",
    "ehfdi demo --help                         # each command's options and examples",
)


def version() -> str:
    """The installed distribution's version, else (run from a checkout) pyproject.toml's."""
    import importlib.metadata  # email, zipfile, csv...: a tenth of a second, for --version only
    import tomllib

    try:
        return importlib.metadata.version("ehfdi")
    except importlib.metadata.PackageNotFoundError:
        with PYPROJECT.open("rb") as f:
            return str(tomllib.load(f)["project"]["version"])


class _Version(argparse.Action):
    """``--version``: prints ``ehfdi X.Y.Z`` and exits 0 (the version looked up only then)."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help="print the version (ehfdi X.Y.Z) and exit")

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: str | Sequence[Any] | None, option_string: str | None = None) -> None:
        print(f"ehfdi {version()}")
        parser.exit(0)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser, with every subcommand (``argv`` naming one: with that one only)."""
    parser = argparse.ArgumentParser(
        prog="ehfdi",
        description="CAN-bus fault detection, isolation and accommodation for "
        "electro-hydraulic servovalve/cylinder axes.",
        epilog=EXAMPLES, formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action=_Version)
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
    from dbc.bus import BusOpenError
    from dbc.config_io import ConfigError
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
