"""A live recorder whose writer never answers: its start gives up after ``START_WAIT_S``
with the reason, and the writer process is killed rather than waited for (a writer that
never read its start-up would wait on its stdin for ever, and the service with it)."""

import stat
import sys
import time
from pathlib import Path

import pytest

from service.recording import recorder as recorder_module
from service.recording.recorder import McapRecorder


def test_a_writer_that_never_answers_is_given_up_and_killed(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    silent = tmp_path / "silent-writer"
    silent.write_text("#!/bin/sh\nexec sleep 60\n")
    silent.chmod(silent.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setattr(sys, "executable", str(silent))
    monkeypatch.setattr(recorder_module, "START_WAIT_S", 0.5)
    started: list[object] = []
    real_popen = recorder_module.subprocess.Popen

    def popen(*args: object, **kwargs: object) -> object:
        proc = real_popen(*args, **kwargs)  # type: ignore[call-overload]
        started.append(proc)
        return proc

    monkeypatch.setattr(recorder_module.subprocess, "Popen", popen)
    t0 = time.monotonic()
    with pytest.raises(OSError, match=r"no answer within 0\.5 s"):
        McapRecorder(tmp_path / "x.mcap", dbc_text="", metadata={})
    assert time.monotonic() - t0 < 10
    (proc,) = started
    assert proc.poll() is not None  # type: ignore[attr-defined]
