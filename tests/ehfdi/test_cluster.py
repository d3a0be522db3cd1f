"""Campaigns and fleet replay on a real Dask cluster (ehfdi/cluster.py): a ``dask scheduler``
and two ``dask worker`` processes on loopback, started here as a user would start them.
Results are the in-process ones bit for bit; a worker that dies loses no result; many logs
replay into one table."""

import dataclasses
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import cloudpickle
import pytest

from ehfdi.cli.main import main as ehfdi
from ehfdi.cluster import run_jobs
from ehfdi.demo import run_scenario
from ehfdi.evaluation import RunSpec, run_one
from ehfdi.scenario import load_scenario

# the jobs defined below travel to the workers by value (the workers cannot import tests)
cloudpickle.register_pickle_by_value(sys.modules[__name__])

DASK = Path(sys.executable).with_name("dask")


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A scheduler and two single-threaded workers; yields the scheduler file's path."""
    tmp = tmp_path_factory.mktemp("dask")
    sfile = tmp / "scheduler.json"
    env = {**os.environ, "DASK_LOGGING__DISTRIBUTED": "error"}
    procs = [subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(sfile)],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not sfile.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert sfile.exists(), "the scheduler did not start"
        for name in ("w1", "w2"):
            procs.append(subprocess.Popen(
                [str(DASK), "worker", "--scheduler-file", str(sfile), "--nthreads", "1",
                 "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1", "--name", name],
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(scheduler_file=str(sfile), timeout="30s") as client:
            client.wait_for_workers(2, timeout=90)
        yield str(sfile)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.slow
def test_evaluate_on_two_workers_is_the_in_process_result_bit_for_bit(
        scheduler: str, tmp_path: Path) -> None:
    out = tmp_path / "e.json"
    scenario = tmp_path / "s1_short.yaml"
    scenario.write_text("name: s1_short\nduration_s: 2.0\nfaults: [{id: S1, onset_s: 1.0}]\n")
    assert ehfdi(["evaluate", "--scenarios", f"healthy,{scenario}", "--runs", "2",
                  "--duration", "2", "--scheduler", scheduler, "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["workers"] == 2 and not doc["interrupted"]
    specs = [RunSpec(n, 1 + i, None, 2.0, None, True, False)
             for n in ("healthy", str(scenario)) for i in range(2)]
    here = json.loads(json.dumps([dataclasses.asdict(run_one(s)) for s in specs]))
    assert doc["runs"] == here


def _die_once(x: int, marker_dir: str) -> int:
    """Kills its worker process the first time it runs for x == 1 (a machine fault)."""
    marker = Path(marker_dir) / "died"
    if x == 1 and not marker.exists():
        marker.touch()
        os._exit(1)
    return x * x


@pytest.mark.slow
def test_a_worker_that_dies_loses_no_result(scheduler: str, tmp_path: Path) -> None:
    marker_dir = str(tmp_path)
    # a lambda: the standard pickle refuses it, so dask sends it with cloudpickle, by value
    fanned = run_jobs(scheduler, 1, lambda x: _die_once(x, marker_dir), list(range(6)),
                      show_progress=False)
    assert (tmp_path / "died").exists()  # the worker did die
    assert fanned.results == [0, 1, 4, 9, 16, 25] and not fanned.interrupted


@pytest.mark.slow
def test_a_fleet_of_logs_replays_into_one_table(scheduler: str, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    fleet = tmp_path / "fleet"
    (fleet / "machine_b").mkdir(parents=True)
    run_scenario(dataclasses.replace(load_scenario("healthy"), duration_s=2.0),
                 record=fleet / "a.mcap")
    run_scenario(dataclasses.replace(load_scenario("S1"), duration_s=10.0),
                 record=fleet / "machine_b" / "b.mcap")
    out = tmp_path / "fleet.json"
    code = ehfdi(["replay", str(fleet), "--scheduler", scheduler, "--json", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    doc = json.loads(out.read_text())
    rows = {Path(r["log"]).name: r for r in doc["logs"]}
    assert set(rows) == {"a.mcap", "b.mcap"} and all(r["match"] for r in rows.values())
    assert rows["a.mcap"]["replayed_decisions"] == []
    assert any(d["kind"] == "detection" for d in rows["b.mcap"]["replayed_decisions"])
    assert "| log | match |" in text and "2 of 2 logs match" in text
    # a name that does not exist is refused before anything runs
    assert ehfdi(["replay", str(fleet), str(tmp_path / "nope.mcap")]) == 2
