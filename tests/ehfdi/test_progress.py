"""``ehfdi/cli/progress.py``: on a terminal one line rewritten in place and ended with a
newline; elsewhere plain lines, at most one per interval, and the last state at the end."""

import io

from ehfdi.cli.progress import CLEAR_TO_END_OF_LINE, PLAIN_INTERVAL_S, Progress


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_on_a_terminal_one_line_is_rewritten_and_ended_with_a_newline() -> None:
    stream, clock = Terminal(), Clock()
    progress = Progress(stream, clock=clock)
    assert progress.terminal
    for k in range(1, 4):
        clock.now += 1.0
        progress.update(f"[{k}/3] seed {k}")
    progress.close()
    text = stream.getvalue()
    assert text == "".join(f"\r[{k}/3] seed {k}{CLEAR_TO_END_OF_LINE}" for k in (1, 2, 3)) + "\n"
    assert text.count("\n") == 1


def test_on_a_terminal_updates_faster_than_the_interval_wait_and_close_writes_the_last() -> None:
    stream, clock = Terminal(), Clock()
    with Progress(stream, clock=clock, terminal_interval_s=0.1) as progress:
        progress.update("a")  # the first at once
        clock.now += 0.01
        progress.update("b")  # too soon: waits
        assert stream.getvalue() == f"\ra{CLEAR_TO_END_OF_LINE}"
        clock.now += 0.01
        progress.update("c")
    assert stream.getvalue() == f"\ra{CLEAR_TO_END_OF_LINE}\rc{CLEAR_TO_END_OF_LINE}\n"


def test_not_a_terminal_plain_lines_at_most_one_per_interval_then_the_last() -> None:
    stream, clock = io.StringIO(), Clock()
    progress = Progress(stream, clock=clock)
    assert not progress.terminal and progress.interval_s == PLAIN_INTERVAL_S
    for k in range(1, 61):  # one update a second for a minute
        clock.now += 1.0
        progress.update(f"[{k}/60]")
    progress.close()
    lines = stream.getvalue().splitlines()
    assert "\r" not in stream.getvalue() and CLEAR_TO_END_OF_LINE not in stream.getvalue()
    assert lines == [f"[{k}/60]" for k in range(10, 61, 10)]


def test_not_a_terminal_a_short_run_writes_only_its_last_state() -> None:
    stream, clock = io.StringIO(), Clock()
    with Progress(stream, clock=clock) as progress:
        for k in range(1, 6):
            clock.now += 0.5
            progress.update(f"[{k}/5]")
    assert stream.getvalue() == "[5/5]\n"


def test_close_with_a_final_text_and_twice() -> None:
    stream = Terminal()
    progress = Progress(stream)
    progress.update("[1/2]")
    progress.close("interrupted at [1/2]")
    progress.close()
    assert stream.getvalue() == (f"\r[1/2]{CLEAR_TO_END_OF_LINE}"
                                 f"\rinterrupted at [1/2]{CLEAR_TO_END_OF_LINE}\n")
    quiet = io.StringIO()
    Progress(quiet).close()
    assert quiet.getvalue() == ""


def test_a_closed_stream_or_one_without_isatty_is_not_a_terminal() -> None:
    closed = io.StringIO()
    closed.close()  # its isatty() raises ValueError
    assert not Progress(closed).terminal

    class Bare:
        def write(self, text: str) -> int:
            return len(text)

        def flush(self) -> None:
            pass

    assert not Progress(Bare()).terminal  # type: ignore[arg-type]
