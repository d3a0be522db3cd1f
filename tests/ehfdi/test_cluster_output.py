"""What a command on a Dask cluster says about it (``ehfdi/cluster.py``): the one line
naming the cluster and its dashboard, Dask's log level for ``-v``, and ``-v`` counted
before or after the command. The campaign's own output is in test_campaign.py."""

import logging
from collections.abc import Callable
from typing import Any

import pytest

from ehfdi.cli.main import build_parser
from ehfdi.cluster import cluster_line, dask_log_level


class FakeClient:
    """A client whose scheduler has ``workers`` workers, the ``services`` given, and
    answers ``run_on_scheduler`` with ``scheduler_answer`` (an exception: refuses)."""

    def __init__(self, workers: int, services: dict[str, int],
                 scheduler_answer: bool | Exception) -> None:
        self.workers, self.services, self.scheduler_answer = workers, services, scheduler_answer
        self.dashboard_link = f"http://10.0.0.5:{services.get('dashboard')}/status"

    def scheduler_info(self) -> dict[str, Any]:
        return {"workers": {f"tcp://w{k}": {} for k in range(self.workers)},
                "services": self.services}

    def run_on_scheduler(self, function: Callable[[], bool]) -> bool:
        assert function() is False  # here, in the tests' process: no dashboard imported
        if isinstance(self.scheduler_answer, Exception):
            raise self.scheduler_answer
        return self.scheduler_answer


def test_a_remote_scheduler_with_a_dashboard_names_it() -> None:
    line = cluster_line(FakeClient(8, {"dashboard": 8787}, True), "tcp://10.0.0.5:8786")
    assert line == ("dask: 8 workers on scheduler tcp://10.0.0.5:8786; "
                    "dashboard: http://10.0.0.5:8787/status")


def test_a_remote_scheduler_with_only_its_http_server_has_no_dashboard() -> None:
    line = cluster_line(FakeClient(1, {"dashboard": 8787}, False), "tcp://10.0.0.5:8786")
    assert line == "dask: 1 worker on scheduler tcp://10.0.0.5:8786; the scheduler runs no dashboard"


def test_a_scheduler_that_refuses_to_run_functions_gets_its_link_shown() -> None:
    client = FakeClient(2, {"dashboard": 8787}, PermissionError("blocked handler"))
    assert cluster_line(client, "sched.json").endswith("dashboard: http://10.0.0.5:8787/status")


def test_a_local_cluster_without_bokeh_says_why_there_is_no_dashboard(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import ehfdi.cluster

    monkeypatch.setattr(ehfdi.cluster, "dashboard_installed", lambda: False)
    line = cluster_line(FakeClient(2, {"dashboard": 8787}, True), None)
    assert line == ("dask: 2 workers on a local cluster; no dashboard (Dask's needs bokeh: "
                    "pip install bokeh)")
    monkeypatch.setattr(ehfdi.cluster, "dashboard_installed", lambda: True)
    assert cluster_line(FakeClient(2, {"dashboard": 41234}, True), None).endswith(
        "dashboard: http://10.0.0.5:41234/status")


def test_dask_logs_warnings_by_default_info_with_v_debug_with_vv() -> None:
    assert [dask_log_level(v) for v in (0, 1, 2, 3)] == [
        logging.WARNING, logging.INFO, logging.DEBUG, logging.DEBUG]


@pytest.mark.parametrize(("argv", "verbose"), [
    (["campaign"], 0), (["-v", "campaign"], 1), (["campaign", "-v"], 1),
    (["campaign", "--verbose", "--verbose"], 2), (["-vv", "evaluate"], 2),
    (["evaluate", "-v"], 1), (["replay", "a.mcap", "b.mcap", "-v"], 1), (["demo"], 0),
])
def test_verbose_is_counted_before_or_after_the_command(argv: list[str], verbose: int) -> None:
    assert build_parser(argv).parse_args(argv).verbose == verbose
