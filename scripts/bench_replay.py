#!/usr/bin/env python
"""Benchmark replay: record a 20 s faulty run, replay it offline, check the match.

1. ``ehfdi demo``'s loop (lockstep, virtual bus, sim node + service) runs ``--scenario``
   (default L1, 20 s) with the MCAP recorder on.
2. :func:`service.recording.replay.replay` streams the log's received frames into a fresh
   service: realtime factor of the replay (logged clock span / wall time of reading and
   replaying the log, which are interleaved) and of the whole command (opening the log,
   building the service from its config and DBC included), whether the frames sent and
   the decisions match the live run, and the detection / isolation times of both.

Usage: ``python scripts/bench_replay.py [--scenario L1] [--duration 20]``; the last line
printed is JSON.
"""

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

from ehfdi.demo import run_scenario
from ehfdi.profiles import replay
from ehfdi.scenario import load_scenario


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="ehfdi replay benchmark")
    ap.add_argument("--scenario", default="L1")
    ap.add_argument("--duration", type=float, default=20.0)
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
    print(json.dumps({
        "scenario": args.scenario, "duration_s": args.duration, "match": r.match,
        "frames": r.frames, "realtime_factor": round(r.realtime_factor, 2),
        "realtime_factor_whole_command": round(args.duration / total_s, 2),
        "recovered_fraction": r.recovered_fraction, "log_mb": round(size_mb, 2),
        "live_realtime_factor_with_recording": round(live.counts.realtime_factor, 2),
        "decisions_live": r.logged_decisions, "decisions_replay": r.replayed_decisions,
    }))
    return 0 if r.match else 1


if __name__ == "__main__":
    sys.exit(main())
