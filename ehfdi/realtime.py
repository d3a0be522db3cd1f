"""The opt-in real-time mode of ``ehfdi service`` and ``ehfdi sim-node`` (``--rt-priority N``).

Three things keep a 1 ms loop on time on a busy Linux machine (docs/realtime.md):

1. ``SCHED_FIFO`` at priority N for every thread of the process, those running now (each
   set by its thread id) and those started later (they inherit it), so a CPU-bound
   process at normal priority cannot take the CPU from the loop when a frame arrives.
   Not ``SCHED_RESET_ON_FORK``: on Linux that flag resets every clone(), threads
   included, so the loop's threads started after it ran at normal priority. A child
   process inherits the policy too; the recorder's writer process, which must not
   compete with the loop, drops it first thing (service/recording/writer.py);
2. ``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page fault on the loop's path (the first
   touch of a page of the heap, or a page evicted under memory pressure);
3. the cyclic garbage collector kept out of the loop: everything allocated at start-up is
   frozen (``gc.freeze``: never scanned again), automatic collection is off, and
   :meth:`Realtime.idle` runs a young-generation collection only when the loop has just
   answered a frame (its slack until the next one) and the young generation has grown past
   the threshold CPython would have used anyway.

Refused with one clear line (exit 2) where the process is not permitted (no root, no
``CAP_SYS_NICE``, no ``rtprio`` limit; a ``memlock`` limit too small to lock the process).
"""

import argparse
import ctypes
import ctypes.util
import gc
import os
from dataclasses import dataclass

_MCL_CURRENT, _MCL_FUTURE = 1, 2

# CPython's own default threshold for a young-generation collection (gc.get_threshold()[0]
# at start-up): idle() collects as often as the interpreter would have, only at other times.
YOUNG_GENERATION_THRESHOLD = 700


@dataclass
class Realtime:
    """What was applied; ``idle()`` is the loop's hook for its slack."""

    priority: int
    locked_memory: bool
    collect_in_slack: bool
    collections: int = 0

    def idle(self) -> None:
        """Collect the young generation if it has grown past the threshold (cheap check)."""
        if gc.get_count()[0] > YOUNG_GENERATION_THRESHOLD:
            gc.collect(0)
            self.collections += 1

    def describe(self) -> str:
        return (f"real-time mode: SCHED_FIFO priority {self.priority}, memory "
                f"{'locked' if self.locked_memory else 'not locked'}, start-up heap frozen, "
                + ("collection in the loop's slack" if self.collect_in_slack
                   else "automatic collection"))


def _mlockall() -> None:
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


def _thread_ids() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:  # no procfs: the calling thread only
        return [0]


def _set_all_threads(policy: int, priority: int) -> None:
    """``policy`` for every thread of this process (a thread that ended meanwhile is
    skipped); PermissionError if the first (the calling thread) is refused."""
    os.sched_setscheduler(0, policy, os.sched_param(priority))
    for tid in _thread_ids():
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(priority))
        except ProcessLookupError:
            continue


def add_realtime_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rt-priority", type=int, metavar="N",
                   help="real-time mode: SCHED_FIFO priority N (1-99), memory locked, the "
                   "garbage collector out of the loop (docs/realtime.md); refused with a "
                   "message where not permitted")


def realtime_from(args: argparse.Namespace, collect_in_slack: bool = True) -> Realtime | None:
    """The real-time mode if ``--rt-priority`` was given (see :func:`enter_realtime`)."""
    if getattr(args, "rt_priority", None) is None:
        return None
    return enter_realtime(args.rt_priority, collect_in_slack)


def enter_realtime(priority: int, collect_in_slack: bool = True) -> Realtime:
    """Apply the three (see the module doc); ConfigError (exit 2) with the reason and the
    fix if the system does not permit it. Call after start-up, before the loop. Without
    ``collect_in_slack`` (a loop that does not call :meth:`Realtime.idle`) the start-up
    heap is frozen but automatic collection stays on."""
    from dbc.config_io import ConfigError

    low, high = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if not low <= priority <= high:
        raise ConfigError("command line", "--rt-priority", f"must be in {low}..{high}")
    try:
        _set_all_threads(os.SCHED_FIFO, priority)
    except PermissionError:
        raise ConfigError("command line", "--rt-priority",
                          f"SCHED_FIFO priority {priority} is not permitted for this process: "
                          "run as root, give the interpreter CAP_SYS_NICE, or raise the rtprio "
                          "limit (/etc/security/limits.conf; in a container, --cap-add "
                          "SYS_NICE)") from None
    try:
        _mlockall()
    except OSError as exc:
        _set_all_threads(os.SCHED_OTHER, 0)
        raise ConfigError("command line", "--rt-priority",
                          f"cannot lock the process's memory ({exc.strerror}): raise the "
                          "memlock limit (ulimit -l unlimited, or LimitMEMLOCK=infinity in "
                          "a systemd unit)") from None
    gc.collect()
    gc.freeze()
    if collect_in_slack:
        gc.disable()
    return Realtime(priority, True, collect_in_slack)


def leave_realtime() -> None:
    """Back to normal scheduling and automatic collection (benchmarks that compare)."""
    _set_all_threads(os.SCHED_OTHER, 0)
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    libc.munlockall()
    gc.unfreeze()
    gc.enable()
