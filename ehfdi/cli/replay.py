"""``ehfdi replay``: feed a log's received frames into a fresh service offline and compare,
or re-send them onto a bus (``--to-bus``)."""

import argparse
import json
import sys
import time
from pathlib import Path

from dbc.bus import BusConfig, add_bus_arguments, open_bus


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
        "With --to-bus the logged received frames are re-sent onto a bus instead.",
    )
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument("--config", metavar="OVERRIDE.yaml",
                   help="partial service config applied onto the one stored in the log")
    p.add_argument("--out", metavar="NEW.mcap", help="record the replayed run to this file")
    p.add_argument("--json", metavar="PATH",
                   help="write match, realtime_factor, frames, recovered_fraction, ... as JSON")
    p.add_argument("--progress", action="store_true",
                   help="show progress on stderr also when it is not a terminal "
                   "(it is shown on a terminal anyway)")
    p.add_argument("--to-bus", action="store_true",
                   help="re-send the logged received frames onto a bus (bus options below)")
    p.add_argument("--realtime", action="store_true",
                   help="with --to-bus: keep the original timing (default: as fast as possible)")
    add_bus_arguments(p)
    p.set_defaults(func=run)


def _to_bus(args: argparse.Namespace) -> int:
    import can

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


def run(args: argparse.Namespace) -> int:
    path = Path(args.log)
    if not path.is_file():
        print(f"ehfdi replay: no such file: {path}", file=sys.stderr)
        return 2
    if args.to_bus:
        return _to_bus(args)
    from service.recording.replay import replay

    shown = [False]

    def progress(fraction: float, t_s: float) -> None:  # on stderr, one line rewritten
        shown[0] = True
        print(f"\rreplaying: {fraction:5.1%} of the log, service t = {t_s:.1f} s",
              end="", file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    try:
        r = replay(path, args.config, args.out,
                   progress=progress if sys.stderr.isatty() or args.progress else None)
    except (OSError, ValueError) as exc:
        print(f"ehfdi replay: cannot read {path}: {exc}", file=sys.stderr)
        return 2
    finally:
        if shown[0]:
            print(file=sys.stderr)
    wall = time.perf_counter() - t0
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
    print("MATCH" if r.match else "NO MATCH")
    if args.out:
        print(f"replayed run recorded to {args.out}")
    if args.json:
        Path(args.json).write_text(json.dumps(r.as_json(), indent=2) + "\n")
        print(f"JSON written to {args.json}")
    return 0
