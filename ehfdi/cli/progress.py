"""Progress of a long command (a campaign's jobs, a replay, a demo run) on one stream.

On a terminal (``stream.isatty()``) it is one line, rewritten in place (``\\r``, the text,
then "clear to end of line" so a shorter text leaves nothing of a longer one), at most
:data:`TERMINAL_INTERVAL_S` apart, and :meth:`Progress.close` ends it with a newline so
what follows starts on a line of its own.

Anywhere else (a log file, a pipe, CI) ``\\r`` would pile every update into one endless
line, and a line per update would bury the result (a 2000-run campaign, a replay's
update every 2000 samples). There it writes plain lines, at most one every
:data:`PLAIN_INTERVAL_S` (10 s), and the last state at :meth:`Progress.close` if it was
not written yet. The reason for 10 s: a log then shows that the command is alive and how
fast it goes (a 20-minute campaign: about 120 lines, whatever its number of runs), well
within the minutes of silence after which CI systems give up on a job, and a run shorter
than 10 s writes just its last state.

    with Progress(sys.stderr) as progress:
        for k, job in enumerate(jobs, 1):
            ...
            progress.update(f"[{k}/{len(jobs)}] {job}")
"""

import sys
import time
from collections.abc import Callable
from types import TracebackType
from typing import TextIO

PLAIN_INTERVAL_S = 10.0
"""Not a terminal: at most one line this often (the module doc says why)."""

TERMINAL_INTERVAL_S = 0.1
"""A terminal: the line is rewritten at most this often (ten times a second is as fast as
it can be read; faster only costs the loop time)."""

CLEAR_TO_END_OF_LINE = "\x1b[K"


def is_terminal(stream: TextIO) -> bool:
    """Whether ``stream`` is a terminal (False for a closed stream or one without isatty)."""
    isatty = getattr(stream, "isatty", None)
    if isatty is None:
        return False
    try:
        return bool(isatty())
    except ValueError:  # closed
        return False


class Progress:
    """One command's progress on ``stream`` (default ``sys.stderr``); see the module doc."""

    def __init__(self, stream: TextIO | None = None, *,
                 plain_interval_s: float = PLAIN_INTERVAL_S,
                 terminal_interval_s: float = TERMINAL_INTERVAL_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.terminal = is_terminal(self.stream)
        self.interval_s = terminal_interval_s if self.terminal else plain_interval_s
        self.clock = clock
        self.lines_written = 0
        self._last_written = clock()
        self._pending: str | None = None
        self._on_line = False
        self._closed = False

    def update(self, text: str) -> None:
        """The progress is now ``text`` (written now, or later if the last was too recent;
        a terminal's first update is written at once)."""
        self._pending = text
        now = self.clock()
        first_on_terminal = self.terminal and not self._on_line
        if first_on_terminal or now - self._last_written >= self.interval_s:
            self._write(text)
            self._last_written = now

    def close(self, final: str | None = None) -> None:
        """The end: ``final`` (or the last update not yet written) written, and on a terminal
        the line ended with a newline. Idempotent."""
        if self._closed:
            return
        self._closed = True
        text = final if final is not None else self._pending
        if text is not None:
            self._write(text)
        if self.terminal and self._on_line:
            self.stream.write("\n")
            self.stream.flush()
            self._on_line = False

    def _write(self, text: str) -> None:
        if self.terminal:
            self.stream.write(f"\r{text}{CLEAR_TO_END_OF_LINE}")
            self._on_line = True
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
        self.lines_written += 1
        self._pending = None

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self.close()
