"""What the benchmark scripts share to time code on a shared machine: duration statistics,
pinning to one CPU, the garbage collector's pauses, and the floor any two-thread exchange
costs here, and the recorder's calls for one sample. Imported by the scripts next to it
(``python scripts/NAME.py`` puts this folder on the path)."""

import contextlib
import gc
import os
import queue
import threading
import time
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from service.node import ServiceNode
    from service.recording.recorder import McapRecorder


def stats_us(ns: np.ndarray) -> dict[str, float]:
    """Median, p99 and max of durations given in ns, in us."""
    us = ns / 1e3
    return {
        "median_us": round(float(np.median(us)), 2),
        "p99_us": round(float(np.percentile(us, 99)), 2),
        "max_us": round(float(np.max(us)), 2),
    }


@contextlib.contextmanager
def pinned(cpu: int | None) -> Iterator[None]:
    """Pin the process to ``cpu`` inside the block (None: leave the affinity alone)."""
    affinity = os.sched_getaffinity(0)
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    try:
        yield
    finally:
        os.sched_setaffinity(0, affinity)


class GcPauses:
    """The garbage collector's pauses while active (its callbacks): count and longest per
    generation [us]."""

    def __init__(self) -> None:
        self.pauses: dict[int, list[float]] = {0: [], 1: [], 2: []}
        self._t0 = 0

    def _callback(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._t0 = time.perf_counter_ns()
        else:
            self.pauses[info["generation"]].append((time.perf_counter_ns() - self._t0) / 1e3)

    def __enter__(self) -> "GcPauses":
        gc.callbacks.append(self._callback)
        return self

    def __exit__(self, *exc: object) -> None:
        gc.callbacks.remove(self._callback)

    def summary(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for g, p in self.pauses.items():
            out[f"gc{g}_count"] = len(p)
            out[f"gc{g}_max_us"] = round(max(p), 1) if p else 0.0
        return out


def thread_wakeup_floor(n: int = 2000) -> dict[str, float]:
    """Round trip of one object between two threads over ``queue.Queue`` [us], with a
    0.5 ms pause between trips: what any two-thread exchange costs on this machine."""
    ping: queue.Queue[int] = queue.Queue()
    pong: queue.Queue[int] = queue.Queue()

    def echo() -> None:
        for _ in range(n):
            pong.put(ping.get(timeout=5.0))

    th = threading.Thread(target=echo)
    th.start()
    trips = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        ping.put(i)
        pong.get(timeout=5.0)
        trips[i] = time.perf_counter_ns() - t0
        time.sleep(0.0005)
    th.join()
    return {k: v for k, v in stats_us(trips).items() if k != "max_us"}


def record_sample(rec: "McapRecorder", t_s: float, node: "ServiceNode",
                  replies: Sequence[tuple[int, bytes]]) -> None:
    """The recorder's calls after a sensor frame was handled, as the service's driver
    makes them: the sample, the frames sent, the tick, the flush."""
    rec.sample(t_s, node)
    for f in replies:
        rec.tx(t_s, *f)
    rec.tick(t_s, node)
    rec.flush()
