"""SIGINT/SIGTERM -> a threading.Event, for the long-running commands; SIGUSR1 -> a
callback (``ehfdi sim-node``: the machine's permission for active tests toggled)."""

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType


@contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """Yield an event that SIGINT and SIGTERM set; restore the previous handlers after."""
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


@contextmanager
def on_sigusr1(action: Callable[[], None]) -> Iterator[None]:
    """Call ``action`` on each SIGUSR1 (in the main thread, between its bytecodes); restore
    the previous handler after."""

    def on_signal(signum: int, frame: FrameType | None) -> None:
        action()

    previous = signal.signal(signal.SIGUSR1, on_signal)
    try:
        yield
    finally:
        signal.signal(signal.SIGUSR1, previous)
