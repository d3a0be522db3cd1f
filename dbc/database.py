"""The contract's DBC database: the file (``dbc/ehfdi.dbc``), loaded once with cantools, and
its node-addressed copies (each message's id moved by its ``NodeIdStride`` per node)."""

from functools import lru_cache
from pathlib import Path
from typing import Final

import cantools
from cantools.database.can import Database

__all__ = ["DBC_PATH", "NODE_IDS", "NODE_ID_STRIDE_ATTRIBUTE", "contract_frame_id", "load_database",
           "node_database"]

DBC_PATH: Final = Path(__file__).with_name("ehfdi.dbc")
"""The contract's DBC file, next to this module."""


@lru_cache(maxsize=4)
def load_database(path: str | Path | None = None) -> Database:
    """Load (once per path, cached) a DBC with cantools ``strict=True``; default DBC_PATH."""
    db = cantools.database.load_file(DBC_PATH if path is None else path, strict=True)
    if not isinstance(db, Database):
        raise TypeError(f"{path} is not a CAN database")
    return db


#: the node ids of the DBC profile: every message's id is its node-1 id in the DBC plus
#: ``NodeIdStride x (node id - 1)``; up to 15 the ids of different nodes never meet
#: (SERVICE_STATUS 0x710.. ends below NODE_STATUS 0x701..'s next block, FAULT_ESTIMATE
#: 0x290.. starts after SUPPLY_DATA 0x281..0x28F, MACHINE_STATUS 0x210.. after VALVE_CMD
#: 0x201..0x20F; FAULT_INJECT and its ACK take 2 per node)
NODE_IDS: Final = range(1, 16)
NODE_ID_STRIDE_ATTRIBUTE: Final = "NodeIdStride"


def contract_frame_id(name: str) -> int:
    """The id of message ``name`` in the contract file (node 1's)."""
    return int(load_database().get_message_by_name(name).frame_id)


def node_database(node_id: int) -> tuple[Database, str]:
    """The contract DBC for the axis with ``node_id`` and its DBC text: each message's id
    moved by its ``NodeIdStride`` attribute (default 1) per node after the first. Node 1
    is the contract file itself (its text unchanged). ValueError outside :data:`NODE_IDS`."""
    if node_id not in NODE_IDS:
        raise ValueError(f"node id {node_id} is outside {NODE_IDS.start}..{NODE_IDS.stop - 1} "
                         "(the DBC profile's node-addressed identifiers)")
    text = DBC_PATH.read_text()
    if node_id == 1:
        return load_database(), text
    db = cantools.database.load_string(text, "dbc", strict=True)
    if not isinstance(db, Database):
        raise TypeError("the contract is not a CAN database")
    definition = db.dbc.attribute_definitions.get(NODE_ID_STRIDE_ATTRIBUTE) if db.dbc else None
    default = int(str(definition.default_value)) if definition is not None else 1
    for m in db.messages:
        attribute = m.dbc.attributes.get(NODE_ID_STRIDE_ATTRIBUTE) if m.dbc else None
        stride = int(attribute.value) if attribute is not None else default
        m.frame_id = m.frame_id + stride * (node_id - 1)
    db.refresh()
    return db, db.as_dbc_string()
