"""The ehfdi CAN contract: ``ehfdi.dbc``, its typed codec and AUTOSAR E2E profile 2.

``from dbc.codec import Codec, Receiver, SensorData, ...``; ``from dbc.e2e import ...``.
"""

from .codec import DBC_PATH, Codec, Receiver, Rejected, RejectReason, load_database
from .e2e import DATA_IDS, CounterRx, CounterTx, E2EStatus

__all__ = [
    "DATA_IDS",
    "DBC_PATH",
    "Codec",
    "CounterRx",
    "CounterTx",
    "E2EStatus",
    "Receiver",
    "RejectReason",
    "Rejected",
    "load_database",
]
