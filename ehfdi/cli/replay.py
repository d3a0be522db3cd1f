"""``ehfdi replay``: feed a log's received frames into a fresh service offline and compare,
or re-send them onto a bus (``--to-bus``); many logs (or directories of them) are replayed
on a Dask cluster with one summary table."""

import argparse
import json
import sys
import time
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dbc.bus_options import add_bus_arguments
from ehfdi.cli.help import HelpFormatter, examples
from ehfdi.cli.progress import Progress
from ehfdi.cluster import add_cluster_arguments, run_jobs

EXAMPLES = examples(
    "ehfdi replay run.mcap                          # the same decisions again?",
    "ehfdi replay run.mcap --config thresholds.yaml --out replayed.mcap --json replay.json",
    "ehfdi replay runs/ --jobs 2 --json fleet.json   # every *.mcap below runs/, on Dask",
    "ehfdi replay run.mcap --to-bus --realtime -i socketcan -c vcan0",
)

if TYPE_CHECKING:
    from service.recording.replay import ReplayResult


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser(
        "replay",
        help="replay an MCAP log into a fresh service (offline) and compare its decisions",
        description="Feed the received frames of LOG (with the exact clock values and the "
        "supervision ticks of the live run) into a new service built from the log's own "
        "config and DBC, as fast as possible, and report whether the frames it sends and "
        "its decisions (detection, isolation, accommodation, with their times) match the "
        "log's. With --config (a partial service YAML applied onto the logged config, e.g. "
        "other thresholds) the differences are the result: this is how detectors are tuned "
        "on field logs. A log cut short (SIGKILL) is read up to its last complete chunk. "
        "With --to-bus the logged received frames are re-sent onto a bus instead. "
        "Several logs, or directories (every *.mcap below them), are replayed as a fleet on a "
        "Dask cluster (--scheduler, default a local cluster of --jobs workers) with one table: "
        "per log match, decisions, alarms, recovered fraction; exit code 1 if any log does not "
        "match.", epilog=EXAMPLES, formatter_class=HelpFormatter,
    )
    p.add_argument("log", metavar="LOG.mcap", nargs="+", help="a log, several, or directories")
    p.add_argument("--config", metavar="OVERRIDE.yaml",
                   help="partial service config applied onto the one stored in the log")
    p.add_argument("--out", metavar="NEW.mcap", help="record the replayed run to this file")
    p.add_argument("--json", metavar="PATH",
                   help="write match, realtime_factor, frames, recovered_fraction, ... as JSON")
    p.add_argument("--progress", action="store_true",
                   help="show progress on stderr also when it is not a terminal (plain lines, "
                   "at most one every 10 s; on a terminal it is shown anyway)")
    p.add_argument("--to-bus", action="store_true",
                   help="re-send the logged received frames onto a bus (bus options below)")
    p.add_argument("--realtime", action="store_true",
                   help="with --to-bus: keep the original timing (default: as fast as possible)")
    add_cluster_arguments(p)
    add_bus_arguments(p)
    p.set_defaults(func=run)


def _to_bus(args: argparse.Namespace) -> int:
    import can

    from dbc.bus import BusConfig, open_bus
    from service.recording.canio import McapReader

    reader = McapReader(args.log)
    frames = [m for m in reader if m.is_rx]  # what the service received
    sent = 0
    with open_bus(BusConfig("virtual", "ehfdi", 1_000_000), args) as bus:
        t0 = time.monotonic()
        first = frames[0].timestamp if frames else 0.0
        for msg in frames:
            if args.realtime:
                delay = t0 + (msg.timestamp - first) - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            try:
                bus.send(msg, timeout=0.1)
                sent += 1
            except can.CanError as exc:
                print(f"ehfdi replay: send failed: {exc}", file=sys.stderr)
        wall = time.monotonic() - t0
    print(f"replay: {sent} of {len(frames)} frames sent onto {args.interface or 'the bus'} "
          f"in {wall:.2f} s" + ("" if reader.recovery is None or reader.recovery.complete else
                                f" (log recovered {reader.recovery.fraction:.1%})"))
    return 0


def fleet_logs(names: list[str]) -> list[Path]:
    """The logs named: files as given, directories as every ``*.mcap`` below them (sorted);
    ValueError names the first that does not exist."""
    logs: list[Path] = []
    for name in names:
        path = Path(name)
        if path.is_dir():
            logs += sorted(path.rglob("*.mcap"))
        elif path.is_file():
            logs.append(path)
        else:
            raise ValueError(f"no such file or directory: {path}")
    return logs


def replay_summary(path: Path, config: str | None) -> dict[str, Any]:
    """One log of a fleet, on a worker: the replay's result as JSON, or the reason it could
    not be read."""
    from ehfdi.profiles import replay

    try:
        r = replay(path, config).as_json()
    except (OSError, ValueError) as exc:
        return {"log": str(path), "error": str(exc)}
    r["log"] = str(path)
    return r


def _alarms(decisions: list[dict[str, Any]]) -> str:
    found = [f"{d['detail']}@{d['t_s']:.2f}" for d in decisions if d["kind"] == "detection"]
    return ", ".join(found) if found else "-"


def fleet_table(rows: list[dict[str, Any]]) -> str:
    """The fleet's Markdown table, one row per log."""
    lines = ["| log | match | decisions logged / replayed | alarms (replayed) | recovered "
             "| x real time |", "|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['log']} | unreadable: {r['error']} | | | | |")
            continue
        lines.append(f"| {r['log']} | {'MATCH' if r['match'] else 'NO MATCH'} | "
                     f"{len(r['logged_decisions'])} / {len(r['replayed_decisions'])} | "
                     f"{_alarms(r['replayed_decisions'])} | {r['recovered_fraction']:.1%} | "
                     f"{r['realtime_factor']:.1f} |")
    return "\n".join(lines) + "\n"


def _fleet(args: argparse.Namespace) -> int:
    if args.out or args.to_bus:
        print("ehfdi replay: --out and --to-bus take one log", file=sys.stderr)
        return 2
    try:
        logs = fleet_logs(args.log)
    except ValueError as exc:
        print(f"ehfdi replay: {exc}", file=sys.stderr)
        return 2
    if not logs:
        print("ehfdi replay: no *.mcap log found", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    fanned = run_jobs(args.scheduler, args.jobs, partial(replay_summary, config=args.config),
                      logs, label=lambda r: Path(r["log"]).name, verbose=args.verbose)
    wall = time.perf_counter() - t0
    rows = fanned.done()
    print(fleet_table(rows), end="")
    matched = sum(1 for r in rows if r.get("match"))
    print(f"{matched} of {len(rows)} logs match; {len(rows)} replayed in {wall:.1f} s on "
          f"{fanned.workers} workers" + (" (interrupted)" if fanned.interrupted else ""))
    if args.json:
        Path(args.json).write_text(json.dumps({"wall_s": wall, "workers": fanned.workers,
                                               "interrupted": fanned.interrupted,
                                               "logs": rows}, indent=1) + "\n")
        print(f"JSON written to {args.json}")
    if fanned.interrupted:
        return 130
    return 0 if matched == len(rows) == len(logs) else 1


def _print_comparison(path: Path, r: "ReplayResult", wall: float) -> None:
    """What the replay read and how its frames and decisions compare with the log's."""
    if r.log_complete:
        print(f"log {path}: complete, {r.frames} received frames, {r.calls} calls")
    else:
        print(f"log {path}: truncated, recovered {r.recovered_fraction:.1%} of the file "
              f"({r.frames} received frames)")
    if r.logged_version != r.replay_version:
        print(f"  note: recorded with ehfdi {r.logged_version or '?'}, replayed with "
              f"{r.replay_version}: other code may decide differently")
    if r.logged_dropped:
        print(f"  the recorder dropped {r.logged_dropped} records: an exact match is not expected")
    print(f"replay: {r.realtime_factor:.1f}x real time (reading and replaying the log), "
          f"{wall:.2f} s wall in total")
    print(f"  frames sent: {r.outputs_compared - r.outputs_differing} of {r.outputs_compared} "
          f"identical" + (f"; first difference at call {r.first_difference['call']}: logged "
                          f"{r.first_difference['logged']}, replayed "
                          f"{r.first_difference['replayed']}" if r.first_difference else ""))
    if r.max_command_difference:
        print(f"  largest valve command difference {r.max_command_difference:.4f}")
    print("  decisions: " + ("identical" if r.decisions_match else "DIFFERENT"))
    width = max((len(f"{d['kind']} {d['detail']}") for d in r.logged_decisions
                 + r.replayed_decisions), default=10)
    for label, ds in (("logged", r.logged_decisions), ("replayed", r.replayed_decisions)):
        if not r.decisions_match or label == "logged":
            for d in ds:
                print(f"    {label:<8} {d['kind'] + ' ' + d['detail']:<{width}}  t = {d['t_s']:.3f} s")


def run(args: argparse.Namespace) -> int:
    if len(args.log) > 1 or Path(args.log[0]).is_dir():
        return _fleet(args)
    args.log = args.log[0]
    path = Path(args.log)
    if not path.is_file():
        print(f"ehfdi replay: no such file: {path}", file=sys.stderr)
        return 2
    if args.to_bus:
        return _to_bus(args)
    from ehfdi.profiles import replay

    shown = Progress(sys.stderr)

    def progress(fraction: float, t_s: float) -> None:
        shown.update(f"replaying: {fraction:5.1%} of the log, service t = {t_s:.1f} s")

    t0 = time.perf_counter()
    try:
        r = replay(path, args.config, args.out,
                   progress=progress if shown.terminal or args.progress else None)
    except (OSError, ValueError) as exc:
        shown.close()
        print(f"ehfdi replay: cannot read {path}: {exc}", file=sys.stderr)
        return 2
    finally:
        shown.close()
    _print_comparison(path, r, time.perf_counter() - t0)
    print("MATCH" if r.match else "NO MATCH")
    if args.out:
        print(f"replayed run recorded to {args.out}")
    if args.json:
        Path(args.json).write_text(json.dumps(r.as_json(), indent=2) + "\n")
        print(f"JSON written to {args.json}")
    return 0
