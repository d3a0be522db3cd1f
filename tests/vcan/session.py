"""The vcan session's parts: the constants of its steps, the candump capture read while it is
written, the OS processes it starts and the session that holds them (used by
``tests/vcan/test_vcan.py``)."""

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-m", "ehfdi.cli.main"]

SENSOR_DATA = 0x181
VALVE_CMD = 0x201
FAULT_STATUS = 0x090
FAULT_INJECT = 0x6E1
FAULT_INJECT_ACK = 0x6E2

CANSEND_AT_PERIODS = 300        # cansend after 0.3 s of simulated time
INJECT_AT_PERIODS = 1500        # ehfdi inject after 1.5 s
RUN_ON_PERIODS = 1000           # stop 1 s after the node acknowledged the injection
CANSEND_FRESHNESS = 0xA5

STARTUP_S = 1800.0              # a process's start (imports, numba) in the emulated VM
STEP_S = 1200.0                 # any other wait
DECODE_LINES = 400              # candump lines fed to `cantools decode` (it is slow in the VM)

_LINE = re.compile(r"^\((\d+\.\d+)\) (\S+) ([0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#([0-9A-Fa-f]*)$")
NODE_STOPPED = re.compile(
    r"sim-node: stopped at t=(\S+) s, (\d+) periods, (\d+) overruns, (\d+) lockstep timeouts, "
    r"commands_ok=(\d+) watchdog_trips=(\d+)")
SERVICE_STOPPED = re.compile(r"service: stopped at t=(\S+) s, samples=(\d+) timeouts=(\d+)")


def process_env() -> dict[str, str]:
    """The environment of the processes the session starts (figures without a display)."""
    env = dict(os.environ)
    env.setdefault("MPLBACKEND", "Agg")
    return env


@dataclass
class Frame:
    can_id: int
    data: bytes
    line: str
    periods: int                # SENSOR_DATA frames captured before this one


class Capture:
    """``candump -L`` output, read incrementally while it is written."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.frames: list[Frame] = []
        self.periods = 0
        self._pos = 0

    def poll(self) -> None:
        if not self.path.exists():
            return
        with self.path.open("rb") as f:
            f.seek(self._pos)
            chunk = f.read()
        end = chunk.rfind(b"\n") + 1
        self._pos += end
        for line in chunk[:end].decode("ascii", "replace").splitlines():
            m = _LINE.match(line.strip())
            if m is None:
                continue
            can_id = int(m[3], 16)
            self.frames.append(Frame(can_id, bytes.fromhex(m[4]), line.strip(), self.periods))
            if can_id == SENSOR_DATA:
                self.periods += 1

    def of(self, can_id: int) -> list[Frame]:
        return [f for f in self.frames if f.can_id == can_id]

    def index(self, can_id: int, data: bytes | None = None, start: int = 0) -> int:
        """The position of the first frame ``can_id`` (with ``data``, if given) from
        ``start`` on; AssertionError if there is none."""
        for i, f in enumerate(self.frames[start:], start):
            if f.can_id == can_id and (data is None or f.data == data):
                return i
        raise AssertionError(f"no frame {can_id:03X}#{data.hex() if data else ''} after {start}")


@dataclass
class Proc:
    name: str
    popen: "subprocess.Popen[bytes]"
    out: Path
    err: Path

    def stdout(self) -> str:
        return self.out.read_text(errors="replace")

    def stderr(self) -> str:
        return self.err.read_text(errors="replace")

    def describe(self, tail: int = 3000) -> str:
        """Exit code and the end of what it printed (the capture is candump's stdout)."""
        return (f"--- {self.name} (exit {self.popen.poll()}) stdout:\n{self.stdout()[-tail:]}\n"
                f"--- {self.name} stderr:\n{self.stderr()[-tail:]}")


@dataclass
class Session:
    dir: Path
    capture: Capture
    procs: dict[str, Proc] = field(default_factory=dict)
    rc: dict[str, int] = field(default_factory=dict)
    cansend: "subprocess.CompletedProcess[str] | None" = None
    cansend_periods: int = 0
    inject_periods: int = 0
    _log: Any = None

    def log(self) -> Any:
        """The service's MCAP log (samples and events), read once."""
        if self._log is None:
            from service.recording import schemas
            from service.recording.reader import read_log

            self._log = read_log(self.dir / "svc.mcap", {schemas.TOPIC_SAMPLE, schemas.TOPIC_EVENTS})
        return self._log

    def report(self) -> str:
        """Everything the processes printed, for assertion messages."""
        return "\n".join(p.describe() for p in self.procs.values())

    def start(self, name: str, cmd: Sequence[str], out: Path | None = None,
              stdin: int = subprocess.DEVNULL) -> Proc:
        out = out or self.dir / f"{name}.out"
        err = self.dir / f"{name}.err"
        with out.open("wb") as o, err.open("wb") as e:
            popen = subprocess.Popen(list(cmd), cwd=REPO, stdin=stdin, stdout=o, stderr=e,
                                     env=process_env())
        proc = Proc(name, popen, out, err)
        self.procs[name] = proc
        return proc

    def wait_for(self, what: str, done: Callable[[], bool], running: Sequence[Proc],
                 timeout_s: float = STEP_S) -> None:
        """Poll ``done`` (after reading the capture) until true; fail early when one of
        ``running`` has exited, or after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            self.capture.poll()
            if done():
                return
            for p in running:
                if p.popen.poll() is not None:
                    pytest.fail(f"{p.name} exited ({p.popen.returncode}) while waiting for "
                                f"{what}\n{self.report()}")
            if time.monotonic() > deadline:
                pytest.fail(f"no {what} within {timeout_s:g} s\n{self.report()}")
            time.sleep(0.2)

    def stop(self, proc: Proc, timeout_s: float = STEP_S) -> int:
        """SIGINT, then its exit code (SIGKILL and fail if it does not exit)."""
        if proc.popen.poll() is None:
            proc.popen.send_signal(signal.SIGINT)
        try:
            rc = proc.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.popen.kill()
            proc.popen.wait()
            pytest.fail(f"{proc.name} did not stop on SIGINT within {timeout_s:g} s\n{self.report()}")
        self.rc[proc.name] = rc
        return rc

    def kill_remaining(self) -> None:
        """SIGKILL every process of the session still running (a fixture's teardown)."""
        for p in self.procs.values():
            if p.popen.poll() is None:
                p.popen.kill()
                p.popen.wait()
