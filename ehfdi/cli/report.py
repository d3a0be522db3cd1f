"""``ehfdi report``: figures and a Markdown summary of one or two service MCAP logs.

Residuals against thresholds, parameter estimates against their bounds and the valve
command come from the first log; the tracking error compares every log given (e.g. a run
with and one without accommodation). Writes residuals.png, estimates.png, tracking.png,
command.png and report.md into ``--out`` (default: the first log's folder).
"""

import argparse
import sys
from pathlib import Path

from ehfdi.cli.help import HelpFormatter, examples

EXAMPLES = examples(
    "ehfdi report run.mcap                          # into run.mcap's folder",
    "ehfdi report accommodated.mcap plain.mcap --out report/",
)


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser(
        "report",
        help="plot an MCAP log (residuals, estimates, tracking, command) with a Markdown summary",
        description=__doc__, epilog=EXAMPLES,
        formatter_class=HelpFormatter,
    )
    p.add_argument("logs", nargs="+", metavar="LOG.mcap",
                   help="service log(s); a second log is compared in the tracking figure")
    p.add_argument("--out", metavar="DIR", help="output folder (default: the first log's folder)")
    p.set_defaults(func=run)


def _error(msg: str) -> int:
    print(f"ehfdi report: {msg}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    logs = [Path(p) for p in args.logs]
    for p in logs:
        try:
            with p.open("rb"):
                pass
        except OSError as exc:
            return _error(f"cannot read {p}: {exc.strerror or exc}")
    out = Path(args.out) if args.out else logs[0].parent
    from service.recording.report import write_report

    try:
        report = write_report(logs, out)
    except (OSError, ValueError) as exc:
        return _error(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    print(f"report: {report}")
    return 0
