#!/usr/bin/env python
"""What bounds the replay's speed: start-up, reading the log, and the per-sample path.

1. ``ehfdi demo``'s loop records ``--scenario`` (default L1) for ``--duration`` s.
2. In one run, ``--repeats`` times each, interleaved:
   - the whole command, ``ehfdi replay LOG`` in a fresh process (wall time);
   - the start-up alone: a fresh process that imports what replay imports and builds the
     service from the log's config (the numba kernels load here), then stops;
   - reading the log alone: every message of the replayed topics, decoded, nothing fed;
   - the replay call in this (warm) process: reading and feeding the service.
3. Prints medians, the shares and the ceilings they set: the whole command cannot be
   faster than duration / start-up, and the loop not faster than duration / reading.

Usage: ``python scripts/replay_limits.py [--scenario L1] [--duration 20] [--repeats 3]``;
the last line printed is JSON; the figures go to ``results/replay_limits.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dbc.compiled import mode as compiled_mode
from ehfdi.demo import run_scenario
from ehfdi.profiles import replay
from ehfdi.results import Figure, write_result
from ehfdi.scenario import load_scenario
from service.recording.reader import LogStream
from service.recording.replay import TOPICS

START_UP_PROGRAM = """
import sys
from ehfdi.profiles import get_profile
from service.recording.reader import LogStream
from service.recording.replay import TOPICS, log_codec, log_config
from service.node import ServiceNode
from service.pipeline import Pipeline
stream = LogStream(sys.argv[1], set(TOPICS))
next(iter(stream))
cfg = log_config(stream.log, None)
codec = log_codec(stream.log)
device, _ = get_profile(cfg.device.profile).replay_device(cfg, codec, stream.log)
node = ServiceNode(Pipeline(cfg), cfg, codec, device)
"""


def _fresh_process_s(arguments: list[str]) -> float:
    started_s = time.perf_counter()
    subprocess.run([sys.executable, *arguments], check=True, capture_output=True)
    return time.perf_counter() - started_s


def _read_only_s(path: Path) -> float:
    started_s = time.perf_counter()
    for _ in LogStream(path, set(TOPICS)):
        pass
    return time.perf_counter() - started_s


def _replay_call_s(path: Path) -> float:
    started_s = time.perf_counter()
    result = replay(path)
    if not result.match:
        raise SystemExit("replay_limits: the replay did not match its log")
    return time.perf_counter() - started_s


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="L1")
    parser.add_argument("--duration", type=float, default=20.0, help="seconds recorded")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    scenario = dataclasses.replace(load_scenario(args.scenario), duration_s=args.duration)
    samples: dict[str, list[float]] = {"whole_s": [], "start_up_s": [], "read_s": [], "replay_s": []}
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "run.mcap"
        run_scenario(scenario, record=path)
        _replay_call_s(path)  # warm: kernels loaded in this process
        for repeat in range(args.repeats):
            samples["whole_s"].append(_fresh_process_s(["-m", "ehfdi.cli.main", "replay", str(path)]))
            samples["start_up_s"].append(_fresh_process_s(["-c", START_UP_PROGRAM, str(path)]))
            samples["read_s"].append(_read_only_s(path))
            samples["replay_s"].append(_replay_call_s(path))
            print(f"repeat {repeat + 1}/{args.repeats}: " + ", ".join(
                f"{key} {values[-1]:.2f}" for key, values in samples.items()), flush=True)
    median = {key: statistics.median(values) for key, values in samples.items()}
    duration_s = args.duration
    feed_s = max(median["replay_s"] - median["read_s"], 1e-9)
    figures = [
        Figure("whole_command_x", "replay, whole command", round(duration_s / median["whole_s"], 1),
               "x real time", goal=">= 100", met=duration_s / median["whole_s"] >= 100),
        Figure("start_up_s", "replay start-up (imports, kernels, service built)",
               round(median["start_up_s"], 2), "s"),
        Figure("whole_command_ceiling_x", "replay ceiling set by start-up alone",
               round(duration_s / median["start_up_s"], 1), "x real time"),
        Figure("read_share", "share of the replay loop spent reading the log",
               round(median["read_s"] / median["replay_s"], 3), ""),
        Figure("loop_x", "replay loop (reading and feeding)",
               round(duration_s / median["replay_s"], 1), "x real time"),
        Figure("feed_x", "per-sample path alone (loop minus reading)", round(duration_s / feed_s, 1),
               "x real time"),
    ]
    for figure in figures:
        print(f"{figure.label}: {figure.value} {figure.unit}")
    data = {"scenario": args.scenario, "duration_s": duration_s, "repeats": args.repeats,
            "mode": compiled_mode(), "median_s": median, "samples_s": samples}
    write_result("replay_limits", figures, script="scripts/replay_limits.py",
                 sources=["scripts/replay_limits.py", "service", "dbc", "ehfdi/profiles"], data=data)
    print(json.dumps({**data, "figures": {f.key: f.value for f in figures}}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
