"""The opt-in real-time mode (ehfdi/realtime.py): applied where permitted (these machines
run the suite as root), refused with one clear line where not (the same process as an
unprivileged user), and the garbage collector kept out of the loop but not switched off."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from support import REPO

from ehfdi.cli.main import main as ehfdi

_PROBE = """
import gc, json, os, threading
from ehfdi.realtime import enter_realtime
from service.recording.recorder import McapRecorder
policies = {}
started = threading.Event()
go = threading.Event()
def before():
    started.set()
    go.wait()
    policies["thread started before"] = os.sched_getscheduler(0)
t0 = threading.Thread(target=before)
t0.start()
started.wait()
rt = enter_realtime(10)
go.set()
t0.join()
t1 = threading.Thread(target=lambda: policies.update({"thread started after":
                                                      os.sched_getscheduler(0)}))
t1.start()
t1.join()
rec = McapRecorder(os.environ["PROBE_MCAP"], dbc_text=open("dbc/ehfdi.dbc").read(),
                   metadata={})
import time
deadline = time.monotonic() + 20  # the writer starts while the loop runs: wait for it
while (writer_policy := os.sched_getscheduler(rec.writer_pid)) != os.SCHED_OTHER \
        and time.monotonic() < deadline:
    time.sleep(0.01)
rec.close()
policy = os.sched_getscheduler(0)
frozen = gc.get_freeze_count()
enabled = gc.isenabled()
class Node:
    pass
for _ in range(2000):  # cyclic garbage, which only the collector frees
    a, b = Node(), Node()
    a.other, b.other = b, a
rt.idle()
print(json.dumps({"policy": policy, "fifo": os.SCHED_FIFO, "frozen": frozen,
                  "threads": policies, "writer": writer_policy, "other": os.SCHED_OTHER,
                  "enabled": enabled, "collections": rt.collections,
                  "young": gc.get_count()[0], "text": rt.describe()}))
"""


@pytest.mark.skipif(os.geteuid() != 0, reason="needs the privilege the mode needs (root)")
def test_the_mode_applies_fifo_and_collects_only_when_asked(tmp_path: Path) -> None:
    """SCHED_FIFO on every thread, those running when the mode starts and those started
    after it (the loop's runtimes; an earlier SCHED_RESET_ON_FORK left those at normal
    priority), the recorder's writer process back at normal priority."""
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                         check=True, timeout=120, cwd=REPO,
                         env={**os.environ, "PROBE_MCAP": str(tmp_path / "probe.mcap")})
    r = json.loads(out.stdout)
    assert r["policy"] == r["fifo"]
    assert r["threads"] == {"thread started before": r["fifo"],
                            "thread started after": r["fifo"]}
    assert r["writer"] == r["other"]
    assert r["frozen"] > 1000 and not r["enabled"]
    assert r["collections"] == 1 and r["young"] < 700
    assert "SCHED_FIFO priority 10, memory locked" in r["text"]


_REFUSED = ("import os\n"
            "from dbc.config_io import ConfigError\n"
            "from ehfdi.realtime import enter_realtime\n"
            "try:\n    enter_realtime(10)\nexcept ConfigError as e:\n    print(e)\n"
            "print(os.sched_getscheduler(0) == os.SCHED_OTHER)")


@pytest.mark.skipif(os.geteuid() != 0 or not shutil.which("setpriv"),
                    reason="needs root and util-linux's setpriv to drop a capability")
@pytest.mark.parametrize(("drop", "limit", "reason"), [
    ("sys_nice", [], "SCHED_FIFO priority 10 is not permitted"),
    ("ipc_lock", ["prlimit", "--memlock=65536:65536"], "cannot lock the process's memory"),
])
def test_a_process_without_the_privilege_is_refused_with_the_reason(
        drop: str, limit: list[str], reason: str) -> None:
    """The same interpreter as root without CAP_SYS_NICE (no FIFO), or without CAP_IPC_LOCK
    and with a 64 KiB memlock limit (no mlockall): refused, left in normal scheduling."""
    cmd = ["setpriv", "--bounding-set", f"-{drop}", "--inh-caps", f"-{drop}", *limit,
           sys.executable, "-c", _REFUSED]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=60)
    lines = out.stdout.strip().splitlines()
    assert reason in lines[0] and "--rt-priority" in lines[0]
    assert lines[-1] == "True"


def test_a_priority_outside_the_range_is_refused_before_anything_runs(capsys) -> None:
    assert ehfdi(["service", "--rt-priority", "0", "--interface", "virtual",
                  "--duration", "0.1"]) == 2
    assert "--rt-priority" in capsys.readouterr().err


@pytest.mark.skipif(os.geteuid() != 0, reason="needs the privilege the mode needs (root)")
def test_the_service_runs_in_real_time_mode() -> None:
    out = subprocess.run([sys.executable, "-m", "ehfdi.cli.main", "service", "--rt-priority",
                          "10", "--interface", "virtual", "--duration", "0.5"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "real-time mode: SCHED_FIFO priority 10" in out.stderr
