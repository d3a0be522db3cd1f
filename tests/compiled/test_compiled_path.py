"""The compiled per-sample path and the interpreted one (the switch ``EHFDI_INTERPRETED``,
``dbc/compiled.py``) on the same work: a fresh lockstep recording, its replay and the
replay of the committed old log, each mode in a process of its own
(``run_paths.py``). Identical frames, byte for byte and at the same times, and identical
decisions; the fresh log's replay a MATCH in both modes."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dbc import compiled

HERE = Path(__file__).resolve().parent


def _run(mode_env: dict[str, str], tmp: Path, name: str) -> dict:
    env = {**os.environ, **mode_env}
    out = tmp / f"{name}.json"
    subprocess.run([sys.executable, str(HERE / "run_paths.py"), str(out), str(tmp / name)],
                   env=env, check=True, cwd=compiled.ROOT)
    return json.loads(out.read_text())


def test_the_build_is_current_where_it_is_required() -> None:
    """On CI (and wherever EHFDI_COMPILED_REQUIRED=1) the test command built the compiled
    path from these sources: it must be the one that runs."""
    if not (os.environ.get("CI") or os.environ.get("EHFDI_COMPILED_REQUIRED") == "1"):
        pytest.skip("neither CI nor EHFDI_COMPILED_REQUIRED=1: the build is not required")
    assert os.environ.get(compiled.SWITCH, "") in ("", "0"), "the switch is set"
    assert compiled.mode() == "compiled", compiled.mode()


@pytest.mark.skipif(compiled.decide() != "compiled" and not os.environ.get("CI"),
                    reason="the compiled path is not built from these sources "
                    "(python scripts/build_compiled.py)")
def test_compiled_and_interpreted_paths_send_the_same_frames_and_decide_the_same(
        tmp_path: Path) -> None:
    fast = _run({compiled.SWITCH: "0"}, tmp_path, "compiled")
    slow = _run({compiled.SWITCH: "1"}, tmp_path, "interpreted")
    assert fast["mode"] == "compiled" and slow["mode"] == "interpreted (switch)"
    assert len(fast["fresh_sent"]) > 10_000
    assert fast["fresh_sent"] == slow["fresh_sent"]
    assert fast["fresh"]["match"] and slow["fresh"]["match"]
    # the old log has not replayed to MATCH since a deliberate change of the detection
    # (tests/service/test_replay_compat.py): the same outcome in both modes
    assert fast["old"]["match"] == slow["old"]["match"]
    for name in ("fresh", "old"):
        assert fast[name]["frames"] == slow[name]["frames"] > 0, name
        assert fast[name]["decisions"] == slow[name]["decisions"], name
        assert fast[name]["decisions"], name  # (L1 and the old L2 log both decide)
        assert fast[name]["sent"] == slow[name]["sent"], name
