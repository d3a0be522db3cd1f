"""One run of the per-sample path, in whichever mode ``dbc.compiled`` decided for this
process, written as JSON for ``test_compiled_path.py`` to compare across the two modes:

- a fresh recording: the L1 scenario (the demo's loop, lockstep: deterministic) for
  ``--duration`` s with the recorder on, and the frames the service sent in it and the
  simulator's received commands as its log holds them;
- the replay of that log and of the committed log recorded before the redesign: frames
  sent and decisions of each replay, and whether each matched its log.

Usage: ``python tests/compiled/run_paths.py OUT.json WORKDIR [--duration S]``.
"""

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from dbc import compiled


def _frames(path: Path) -> list[list[Any]]:
    from service.recording import schemas
    from service.recording.reader import read_log

    log = read_log(path, {schemas.TOPIC_TX})
    return [[m.log_time_ns, m.data["id"], m.data["data"]] for m in log.messages(schemas.TOPIC_TX)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("workdir")
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args(argv)
    from ehfdi.demo import run_scenario
    from ehfdi.profiles import replay
    from ehfdi.scenario import load_scenario

    work = Path(args.workdir)
    work.mkdir(parents=True, exist_ok=True)
    fresh = work / "fresh.mcap"
    sc = dataclasses.replace(load_scenario("L1"), duration_s=args.duration)
    run_scenario(sc, record=fresh)
    old = Path(__file__).resolve().parents[1] / "data" / "replay_l2_before_redesign.mcap"
    result: dict[str, Any] = {"mode": compiled.mode(), "fresh_sent": _frames(fresh)}
    for name, log in (("fresh", fresh), ("old", old)):
        out = work / f"{name}_replayed.mcap"
        r = replay(log, out=out)
        result[name] = {"match": r.match, "frames": r.frames,
                        "decisions": r.replayed_decisions, "sent": _frames(out)}
    Path(args.out).write_text(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
