"""Shared fixtures: the shipped configs, addressed from this file (tests run from anywhere)."""

from pathlib import Path

import pytest

from sim_node.params import PlantConfig, load_plant

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def plant() -> PlantConfig:
    return load_plant(REPO / "config" / "plant.yaml")
