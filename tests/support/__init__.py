"""What the tests share beyond fixtures (``tests/conftest.py``): the repository's root, a sim
node running in a thread, and the frame and strategy helpers of ``codec_cases`` and
``service_frames``. Importable as ``support`` (pytest's ``pythonpath`` names ``tests``)."""

import contextlib
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path

import can

from service.config import ServiceConfig
from sim_node.config import TimingConfig
from sim_node.node import SimNode
from sim_node.runtime import NodeRuntime

REPO = Path(__file__).resolve().parents[2]
"""The repository's root (tests run from anywhere)."""


def seed_policy(cfg: ServiceConfig) -> ServiceConfig:
    """``cfg`` with the seed's policy: no active tests, every isolation accommodated. For
    the tests of the accommodation's own mechanics (its compensation, hand-over, checks,
    safe stop), which the shipped confirmed-only policy would reach only after a test."""
    import dataclasses

    return dataclasses.replace(
        cfg, fdi=dataclasses.replace(cfg.fdi, active_tests="never"),
        accommodation=dataclasses.replace(cfg.accommodation, confirmed_only=False))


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
