"""Shared fixtures: the shipped configs (addressed from the repository, so tests run from
anywhere). Hypothesis profiles: ``ci`` (derandomized) when the environment has ``CI`` set,
else ``dev`` (random exploration); ``HYPOTHESIS_PROFILE`` chooses one explicitly.

Layout: one folder per package (``dbc``, ``sim_node``, ``service``, ``ehfdi``; ``vcan`` for
the SocketCAN suite), helpers in ``support``. ``pytest -m "not slow"`` is the quick loop."""

import os

import pytest
from hypothesis import settings
from support import REPO

from service.config import ServiceConfig, load_service_config
from sim_node.params import PlantConfig, load_plant

# CI: the same examples on every run (derived from each test's code), no example database
# carried between runs, and a failure printed with its example and a reproduce_failure
# blob, so a CI log is enough to replay it. Locally: new random examples every run (a
# failure found so becomes an explicit @example or test case).
settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.register_profile("dev", print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev"))


@pytest.fixture(scope="session")
def plant() -> PlantConfig:
    """The simulator's truth, ``config/plant.yaml``."""
    return load_plant(REPO / "config" / "plant.yaml")


@pytest.fixture(scope="session")
def cfg() -> ServiceConfig:
    """The service's shipped config, ``config/service.yaml``."""
    return load_service_config()
