"""Independent, seeded jobs (campaign runs, evaluation runs, log replays) on a Dask cluster.

``--scheduler ADDRESS`` connects to a running ``dask scheduler`` (a dask-jobqueue or
Kubernetes cluster included: anything with a scheduler address); without it an in-process
``LocalCluster`` is started with ``--jobs`` single-threaded worker processes on loopback and
closed at the end (nothing to start by hand). Every job is a pure function of its argument
(the seed is in it), so where it runs does not change its result; results come back in the
order of the arguments. A job whose worker dies is re-run elsewhere by the scheduler (up to
its ``allowed-failures``) and a job that raises is retried ``RETRIES`` times before the
error reaches the caller. Ctrl-C cancels the jobs not yet finished and returns those done.

Quiet by default: Dask's scheduler, nanny and worker processes log their life cycle at INFO
(a dozen lines before the first result); below WARNING those are shown only with
``-v``/``--verbose`` (``-vv``: debug). One line on stderr says which cluster runs the jobs
and where its dashboard is (a local cluster serves one on loopback when bokeh, which Dask's
dashboard needs, is installed); the progress is ``ehfdi/cli/progress.py``'s.
"""

import argparse
import importlib.util
import logging
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from ehfdi.cli.progress import Progress

T = TypeVar("T")
R = TypeVar("R")

# A job that raised is run again this many times: a worker can fail for reasons of its
# machine (memory, a killed process, a full disk), which a second try on another worker
# does not share; a deterministic error raises again and then reaches the caller.
RETRIES = 2


VERBOSE_HELP = ("also Dask's scheduler and worker logs (-vv: debug); default: their "
                "warnings and errors only")


def add_cluster_arguments(p: argparse.ArgumentParser, verbose_help: str = VERBOSE_HELP) -> None:
    """``--scheduler``, ``--jobs`` and ``-v/--verbose`` (a count, as ``ehfdi -v``'s: given
    after the command it replaces the count given before it)."""
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on this Dask scheduler (tcp://host:8786 or a scheduler JSON file); "
                   "default: an in-process local cluster of --jobs workers")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="worker processes of the local cluster (default: the machine's cores)")
    p.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                   help=verbose_help)


def dask_log_level(verbose: int) -> int:
    """The level of Dask's own loggers (``distributed``) for ``-v`` given ``verbose`` times."""
    return logging.WARNING if verbose <= 0 else logging.INFO if verbose == 1 else logging.DEBUG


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
def open_client(scheduler: str | None, jobs: int, verbose: int = 0) -> Iterator[Any]:
    """A ``distributed.Client`` on ``scheduler`` or on a fresh local cluster of ``jobs``
    single-threaded worker processes bound to 127.0.0.1 (a dashboard on loopback if bokeh
    is installed). Dask's loggers at :func:`dask_log_level` meanwhile, in this process and
    in the local cluster's workers."""
    from dbc.config_io import ConfigError

    if jobs < 1:
        raise ConfigError("command line", "--jobs", "need jobs >= 1")
    import dask
    import distributed  # noqa: F401 (first: importing it sets its logger's level, below)

    # distributed sets its logger to INFO when imported (distributed/config.py); the
    # scheduler and nannies of a local cluster run in this process and log through it
    dask_logger = logging.getLogger("distributed")
    level_before = dask_logger.level
    try:
        with dask.config.set({"distributed.worker.daemon": False,
                              "distributed.admin.tick.limit": "10s"}):
            dask_logger.setLevel(dask_log_level(verbose))
            if scheduler:
                with _remote_client(scheduler) as client:
                    yield client
            else:
                with _local_client(jobs, verbose) as client:
                    yield client
    finally:
        dask_logger.setLevel(level_before)


@contextmanager
def _remote_client(scheduler: str) -> Iterator[Any]:
    from distributed import Client

    from dbc.config_io import ConfigError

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


@contextmanager
def _local_client(jobs: int, verbose: int) -> Iterator[Any]:
    from distributed import Client, LocalCluster

    # silence_logs: the level of the worker processes' own log handlers, which distributed
    # installs there (those processes never see this one's logging config)
    cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                           host="127.0.0.1", silence_logs=dask_log_level(verbose),
                           dashboard_address="127.0.0.1:0" if dashboard_installed() else None)
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def dashboard_installed() -> bool:
    """Whether Dask's dashboard can run here (it needs bokeh)."""
    return importlib.util.find_spec("bokeh") is not None


def _scheduler_serves_dashboard(client: Any) -> bool:
    """Whether the scheduler runs Dask's dashboard: it always has an HTTP server (on the
    dashboard's port, as the ``dashboard`` service), with the dashboard's pages only if it
    imported them (bokeh installed there, the dashboard not switched off)."""
    try:
        return bool(client.run_on_scheduler(
            lambda: "distributed.dashboard.scheduler" in sys.modules))
    except Exception:  # the scheduler refuses to run functions: the HTTP server is all we know
        return True


def cluster_line(client: Any, scheduler: str | None) -> str:
    """One line: which cluster runs the jobs, and where its dashboard is (if it runs one)."""
    workers = len(client.scheduler_info().get("workers", {}))
    where = f"scheduler {scheduler}" if scheduler else "a local cluster"
    services = client.scheduler_info().get("services", {})
    if "dashboard" in services and (
            dashboard_installed() if scheduler is None else _scheduler_serves_dashboard(client)):
        dashboard = f"dashboard: {client.dashboard_link}"
    elif scheduler is None:
        dashboard = "no dashboard (Dask's needs bokeh: pip install bokeh)"
    else:
        dashboard = "the scheduler runs no dashboard"
    return f"dask: {workers} worker{'' if workers == 1 else 's'} on {where}; {dashboard}"


def fan_out(client: Any, job: Callable[[T], R], args: Sequence[T],
            label: Callable[[R], str] = lambda r: "",
            show_progress: bool = True) -> Fanned[R]:
    """``job`` over ``args`` on ``client``'s cluster; progress on stderr (done/total, the
    last result's label, elapsed time: ``ehfdi/cli/progress.py``)."""
    from distributed import as_completed

    futures = [client.submit(job, a, pure=False, retries=RETRIES) for a in args]
    index = {f.key: i for i, f in enumerate(futures)}
    results: list[R | None] = [None] * len(futures)
    workers = len(client.scheduler_info().get("workers", {}))
    t0 = time.perf_counter()
    interrupted = False
    done = 0
    progress = Progress(sys.stderr) if show_progress and futures else None
    try:
        for fut in as_completed(futures):
            r = fut.result()
            results[index[fut.key]] = r
            done += 1
            if progress is not None:
                progress.update(f"[{done}/{len(futures)}] {label(r)} "
                                f"{time.perf_counter() - t0:7.1f} s")
    except KeyboardInterrupt:
        interrupted = True
        client.cancel(futures)
        if progress is not None:
            progress.close()
        print(f"interrupted: {done} of {len(futures)} jobs finished", file=sys.stderr)
    finally:
        if progress is not None:
            progress.close()
    return Fanned(results, interrupted, workers)


def run_jobs(scheduler: str | None, jobs: int, job: Callable[[T], R], args: Sequence[T],
             label: Callable[[R], str] = lambda r: "",
             show_progress: bool = True, verbose: int = 0) -> Fanned[R]:
    """``fan_out`` on a client opened for the call (Dask's logs at ``verbose``; the
    cluster's line on stderr with the progress)."""
    with open_client(scheduler, jobs, verbose) as client:
        if show_progress:
            print(cluster_line(client, scheduler), file=sys.stderr, flush=True)
        return fan_out(client, job, args, label, show_progress)
