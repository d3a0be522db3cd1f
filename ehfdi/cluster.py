"""Independent, seeded jobs (campaign runs, evaluation runs, log replays) on a Dask cluster.

``--scheduler ADDRESS`` connects to a running ``dask scheduler`` (a dask-jobqueue or
Kubernetes cluster included: anything with a scheduler address); without it an in-process
``LocalCluster`` is started with ``--jobs`` single-threaded worker processes on loopback and
closed at the end (nothing to start by hand). Every job is a pure function of its argument
(the seed is in it), so where it runs does not change its result; results come back in the
order of the arguments. A job whose worker dies is re-run elsewhere by the scheduler (up to
its ``allowed-failures``) and a job that raises is retried ``RETRIES`` times before the
error reaches the caller. Ctrl-C cancels the jobs not yet finished and returns those done.
"""

import argparse
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from dbc.config_io import ConfigError

T = TypeVar("T")
R = TypeVar("R")

# A job that raised is run again this many times: a worker can fail for reasons of its
# machine (memory, a killed process, a full disk), which a second try on another worker
# does not share; a deterministic error raises again and then reaches the caller.
RETRIES = 2


def add_cluster_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on this Dask scheduler (tcp://host:8786 or a scheduler JSON file); "
                   "default: an in-process local cluster of --jobs workers")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="worker processes of the local cluster (default: the machine's cores)")


@dataclass
class Fanned(Generic[R]):
    """Results in the order of the arguments (``None`` where a job did not finish because
    of Ctrl-C), and whether Ctrl-C stopped the run."""

    results: list[R | None]
    interrupted: bool
    workers: int

    def done(self) -> list[R]:
        return [r for r in self.results if r is not None]


@contextmanager
def open_client(scheduler: str | None, jobs: int) -> Iterator[Any]:
    """A ``distributed.Client`` on ``scheduler`` or on a fresh local cluster of ``jobs``
    single-threaded worker processes bound to 127.0.0.1 (no dashboard)."""
    if jobs < 1:
        raise ConfigError("command line", "--jobs", "need jobs >= 1")
    import dask
    from distributed import Client, LocalCluster

    # Workers are told to stay quiet about their own life cycle; the caller shows progress.
    with dask.config.set({"distributed.worker.daemon": False,
                          "distributed.admin.tick.limit": "10s",
                          "logging.distributed": "error"}):
        if scheduler:
            kwargs: dict[str, Any] = ({"scheduler_file": scheduler}
                                      if scheduler.endswith(".json") else {"address": scheduler})
            try:
                client = Client(timeout="20s", **kwargs)
            except (OSError, TimeoutError, ValueError) as exc:
                raise ConfigError("command line", "--scheduler",
                                  f"cannot connect to {scheduler}: {exc}") from exc
            try:
                yield client
            finally:
                client.close()
            return
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None)
        try:
            client = Client(cluster)
            try:
                yield client
            finally:
                client.close()
        finally:
            cluster.close()


def fan_out(client: Any, job: Callable[[T], R], args: Sequence[T],
            label: Callable[[R], str] = lambda r: "",
            show_progress: bool = True) -> Fanned[R]:
    """``job`` over ``args`` on ``client``'s cluster; progress on stderr (one line
    rewritten: done/total, the last result's label, elapsed time)."""
    from distributed import as_completed

    futures = [client.submit(job, a, pure=False, retries=RETRIES) for a in args]
    index = {f.key: i for i, f in enumerate(futures)}
    results: list[R | None] = [None] * len(futures)
    workers = len(client.scheduler_info().get("workers", {}))
    t0 = time.perf_counter()
    interrupted = False
    done = 0
    try:
        for fut in as_completed(futures):
            r = fut.result()
            results[index[fut.key]] = r
            done += 1
            if show_progress:
                print(f"\r[{done}/{len(futures)}] {label(r)} {time.perf_counter() - t0:7.1f} s",
                      end="", file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        interrupted = True
        client.cancel(futures)
        print(f"\ninterrupted: {done} of {len(futures)} jobs finished", file=sys.stderr)
    finally:
        if show_progress and futures:
            print(file=sys.stderr)
    return Fanned(results, interrupted, workers)


def run_jobs(scheduler: str | None, jobs: int, job: Callable[[T], R], args: Sequence[T],
             label: Callable[[R], str] = lambda r: "",
             show_progress: bool = True) -> Fanned[R]:
    """``fan_out`` on a client opened for the call."""
    with open_client(scheduler, jobs) as client:
        return fan_out(client, job, args, label, show_progress)
