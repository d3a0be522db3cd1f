#!/usr/bin/env python
"""Benchmark replay: record a 20 s faulty run, replay it offline, check the match.

1. ``ehfdi demo``'s loop (lockstep, virtual bus, sim node + service) runs ``--scenario``
   (default L1, 20 s) with the MCAP recorder on.
2. :func:`service.recording.replay.replay` streams the log's received frames into a fresh
   service: realtime factor of the replay (logged clock span / wall time of reading and
   replaying the log, which are interleaved) and of the whole command (opening the log,
   building the service from its config and DBC included), whether the frames sent and
   the decisions match the live run, and the detection / isolation times of both.

Usage: ``python scripts/bench_replay.py [--scenario L1] [--duration 20] [--result NAME |
--no-result]``; the last line printed is JSON; the figures go to ``results/replay.json``
(ehfdi/results.py).
"""

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from ehfdi.demo import run_scenario
from ehfdi.profiles import replay
from ehfdi.results import Figure, add_result_options, result_name, write_result
from ehfdi.scenario import load_scenario

SOURCES = ["service", "dbc", "sim_node", "ehfdi/profiles", "ehfdi/demo.py", "ehfdi/frame_loop.py",
           "ehfdi/wiring.py"]
"""Replay runs the whole service per received frame; the live run the demo's loop."""
REPLAY_GOAL_X = 100.0


def figures(out: dict[str, Any]) -> list[Figure]:
    rf = float(out["realtime_factor"])
    return [
        Figure("replay_realtime_factor", f"replay of a {out['duration_s']:g} s {out['scenario']} "
               "log, reading and replaying, realtime factor", rf, "x",
               f">= {REPLAY_GOAL_X:g}x", rf >= REPLAY_GOAL_X, headline=True),
        Figure("replay_whole_command_realtime_factor",
               "replay, the whole command (opening the log, building the service), realtime "
               "factor", out["realtime_factor_whole_command"], "x"),
        Figure("replay_matches_live", "replayed frames and decisions identical to the live run",
               out["match"], "", "identical", bool(out["match"])),
        Figure("frames", "frames replayed", out["frames"], "frames"),
        Figure("log_mb", "MCAP log size", out["log_mb"], "MB"),
        Figure("live_realtime_factor_with_recording", "the live run with recording, realtime "
               "factor", out["live_realtime_factor_with_recording"], "x"),
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="ehfdi replay benchmark")
    ap.add_argument("--scenario", default="L1")
    ap.add_argument("--duration", type=float, default=20.0)
    add_result_options(ap, "replay")
    args = ap.parse_args(argv)
    sc = dataclasses.replace(load_scenario(args.scenario), duration_s=args.duration)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        t0 = time.perf_counter()
        live = run_scenario(sc, record=path)
        record_s = time.perf_counter() - t0
        size_mb = path.stat().st_size / 1e6
        t0 = time.perf_counter()
        r = replay(path)
        total_s = time.perf_counter() - t0
    det = {d["kind"]: d for d in r.logged_decisions}
    rep = {d["kind"]: d for d in r.replayed_decisions}
    print(f"live run {args.scenario} {args.duration:g} s with recording: {record_s:.1f} s wall "
          f"({live.counts.realtime_factor:.2f}x real time), log {size_mb:.1f} MB, "
          f"{live.counts.recorder_dropped} records dropped")
    print(f"replay: {r.frames} frames, {r.realtime_factor:.1f}x real time reading and replaying, "
          f"whole command {args.duration / total_s:.1f}x ({total_s:.2f} s incl. set-up)")
    for kind in ("detection", "isolation"):
        a, b = det.get(kind), rep.get(kind)
        print(f"  {kind:<9} live {a['t_s'] if a else '-'} s {a['detail'] if a else ''}   "
              f"replay {b['t_s'] if b else '-'} s {b['detail'] if b else ''}")
    print(f"  frames identical {r.outputs_compared - r.outputs_differing}/{r.outputs_compared}, "
          f"decisions {'identical' if r.decisions_match else 'DIFFERENT'}: "
          f"{'MATCH' if r.match else 'NO MATCH'}")
    out: dict[str, Any] = {
        "scenario": args.scenario, "duration_s": args.duration, "match": r.match,
        "frames": r.frames, "realtime_factor": round(r.realtime_factor, 2),
        "realtime_factor_whole_command": round(args.duration / total_s, 2),
        "recovered_fraction": r.recovered_fraction, "log_mb": round(size_mb, 2),
        "live_realtime_factor_with_recording": round(live.counts.realtime_factor, 2),
        "decisions_live": r.logged_decisions, "decisions_replay": r.replayed_decisions,
    }
    target = result_name(args)
    if target is not None:
        write_result(target, figures(out), script="scripts/bench_replay.py", sources=SOURCES,
                     data=out)
    print(json.dumps(out))
    return 0 if r.match else 1


if __name__ == "__main__":
    sys.exit(main())
