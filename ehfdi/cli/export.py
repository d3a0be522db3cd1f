"""``ehfdi export``: a log's raw CAN frames in a python-can format (.asc, .blf, .log, ...)."""

import argparse
import sys
from pathlib import Path

from ehfdi.cli.help import HelpFormatter, examples

EXAMPLES = examples(
    "ehfdi export run.mcap run.asc                  # Vector ASCII, both directions",
    "ehfdi export run.mcap received.log --frames rx  # can-utils candump -l",
    "ehfdi export run.mcap sent.blf --frames tx",
)


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser(
        "export",
        help="export a log's raw CAN frames to .asc/.blf/.log/.csv/.trc (python-can writers)",
        description="Write the raw frames of an MCAP log (received, sent or both) with "
        "python-can's writer for OUT's suffix: .asc (Vector ASCII), .blf (Vector binary), "
        ".log (can-utils candump -l), .csv, .trc, .mf4 ... The result plays back with "
        "`python -m can.player OUT` onto any python-can bus.",
        epilog=EXAMPLES, formatter_class=HelpFormatter,
    )
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument("out", metavar="OUT")
    p.add_argument("--frames", choices=("rx", "tx", "both"), default="both",
                   help="which frames: received by the service, sent by it, or both (default)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from service.recording.canio import export

    if not Path(args.log).is_file():
        print(f"ehfdi export: no such file: {args.log}", file=sys.stderr)
        return 2
    try:
        n = export(args.log, args.out, args.frames)
    except ValueError as exc:  # unknown suffix
        print(f"ehfdi export: {exc}", file=sys.stderr)
        return 2
    print(f"{n} frames written to {args.out}")
    return 0
