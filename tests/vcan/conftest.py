"""The vcan suite: every test under tests/vcan needs a live SocketCAN interface.

``scripts/run-vcan-tests`` runs it with ``EHFDI_VCAN=vcan0``: on the host when its kernel
has CAN, otherwise inside a virtme-ng VM. Every test here is marked ``vcan``; without
``EHFDI_VCAN`` the tests skip with the reason in ``EHFDI_VCAN_UNAVAILABLE`` (set by the
runner when neither real CAN nor the VM could be had), so a plain ``pytest`` run lists
them as skipped instead of failing on a missing interface.
"""

import os
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
DEFAULT_REASON = "run through scripts/run-vcan-tests: needs vcan0"


@pytest.hookimpl(tryfirst=True)  # before -m selects on the marker
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # conftest hooks see the whole session's items: only touch this folder's
    mine = [item for item in items if HERE in Path(str(item.path)).resolve().parents]
    skip = None
    if not os.environ.get("EHFDI_VCAN"):
        skip = pytest.mark.skip(reason=os.environ.get("EHFDI_VCAN_UNAVAILABLE") or DEFAULT_REASON)
    for item in mine:
        item.add_marker(pytest.mark.vcan)
        if skip is not None:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def channel() -> str:
    """The SocketCAN interface the suite runs on (``EHFDI_VCAN``, e.g. vcan0)."""
    return os.environ["EHFDI_VCAN"]
