"""Shared fixtures: the shipped configs, addressed from this file (tests run from anywhere);
a sim node running on a virtual bus. Hypothesis profiles: ``ci`` (derandomized) when the
environment has ``CI`` set, else ``dev`` (random exploration); ``HYPOTHESIS_PROFILE``
chooses one explicitly."""

import contextlib
import os
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import pytest
from hypothesis import settings

from sim_node.config import TimingConfig
from sim_node.node import SimNode
from sim_node.params import PlantConfig, load_plant
from sim_node.runtime import NodeRuntime

REPO = Path(__file__).resolve().parent.parent

# CI: the same examples on every run (derived from each test's code), no example database
# carried between runs, and a failure printed with its example and a reproduce_failure
# blob, so a CI log is enough to replay it. Locally: new random examples every run (a
# failure found so becomes an explicit @example or test case).
settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.register_profile("dev", print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev"))


@pytest.fixture(scope="session")
def plant() -> PlantConfig:
    return load_plant(REPO / "config" / "plant.yaml")


@contextlib.contextmanager
def node_running(node: SimNode) -> Iterator[tuple[str, NodeRuntime]]:
    """``node`` in lockstep (nobody answering) in a thread on a fresh virtual channel:
    yields the channel's name and the runtime; stopped on exit."""
    channel = f"test-{uuid.uuid4().hex}"
    stop = threading.Event()
    with can.Bus(interface="virtual", channel=channel) as bus:
        rt = NodeRuntime(bus, node, TimingConfig("lockstep", 0.005))
        th = threading.Thread(target=rt.run, args=(stop,), daemon=True)
        th.start()
        try:
            yield channel, rt
        finally:
            stop.set()
            th.join(5)
