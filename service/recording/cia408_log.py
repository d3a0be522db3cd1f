"""What a CiA 408 log carries besides the DBC profile's: the link the boot established
(PDO maps, scaling, SYNC counter, what the boot downloaded) as an attachment, the valve's
dictionary (EDS/DCF) as another, the valve's configuration as a DCF (the dictionary with
the boot's downloads as ParameterValue and the node id, written by canopen's exporter, so
CANopen tools open it) as a third, and a DBC that describes this valve's CANopen frames,
so the writer decodes them into topics of their own (``/decoded/CO_TPDO1`` ...) as it
decodes the DBC profile's.

The CANopen DBC is generated from the link (never written by hand for a node id): SYNC,
NMT, the RPDO and TPDOs with their mapped objects in SI units, EMCY and the heartbeat. The
DBC profile's messages whose identifiers this node's COB-IDs take (SENSOR_DATA 0x181,
VALVE_CMD 0x201, SUPPLY_DATA 0x281, NODE_STATUS 0x701 on node 1) are not sent on a CiA 408
bus and are left out of the decoding; the service's own messages stay.
"""

import io
import json
import struct
from pathlib import Path
from typing import Any

import canopen
import cantools
from cantools.database.can import Database

from dbc import cia408 as co
from dbc.codec import Codec
from service.cia408_device import CiA408Device, ValveLink
from service.config import ServiceConfig
from service.recording.session import LogExtension

LINK_ATTACHMENT = "cia408_link.json"
EDS_ATTACHMENT = "valve_dictionary.eds"
DCF_ATTACHMENT = "valve_configuration.dcf"


def dcf_text(link: ValveLink, dictionary: Path | str = co.EDS_PATH) -> str:
    """The valve's configuration as a DCF: ``dictionary`` for the link's node id, with each
    object the boot downloaded (``link.written``) as its ParameterValue."""
    od = co.load_dictionary(link.node_id, dictionary)
    od.node_id = link.node_id
    for index, subindex, value in link.written:
        obj: Any = od[index]
        nested = isinstance(obj, canopen.objectdictionary.ODRecord | canopen.objectdictionary.ODArray)
        var = obj[subindex] if nested else obj
        var.value = value
    out = io.StringIO()
    canopen.objectdictionary.eds.export_dcf(od, out)  # type: ignore[no-untyped-call]
    return out.getvalue()

_NAMES = {(co.STATUS_WORD, 0): ("StatusWord", 1.0, ""),
          (co.CONTROL_WORD, 0): ("ControlWord", 1.0, ""),
          (co.SPOOL_ACTUAL, 1): ("SpoolActual", None, "1"),
          (co.SPOOL_SETPOINT, 1): ("SpoolSetpoint", None, "1"),
          (co.POSITION_ACTUAL, 1): ("Position", "position", "m"),
          (co.P1_ACTUAL, 1): ("P1", "p1", "Pa"),
          (co.P2_ACTUAL, 1): ("P2", "p2", "Pa"),
          (co.SUPPLY_ACTUAL, 1): ("SupplyPressure", "supply", "Pa")}


def _layout_json(layout: co.PdoLayout) -> dict[str, Any]:
    return {"entries": [list(e) for e in layout.entries], "format": layout.struct.format}


def _layout(data: dict[str, Any]) -> co.PdoLayout:
    return co.PdoLayout(tuple((int(i), int(s)) for i, s in data["entries"]),
                        struct.Struct(data["format"]))


def link_json(link: ValveLink, sync_produced_here: bool,
              heartbeat_produced_here: bool = True) -> str:
    """The link as JSON (and whether this side produced the SYNC and the master's
    heartbeat, which replay must repeat)."""
    def scaling(s: co.Scaling | None) -> list[int] | None:
        return None if s is None else [s.unit, s.prefix]

    return json.dumps({
        "node_id": link.node_id, "tpdo1": _layout_json(link.tpdo1),
        "tpdo2": _layout_json(link.tpdo2), "rpdo": _layout_json(link.rpdo),
        "position": scaling(link.position), "p1": scaling(link.p1), "p2": scaling(link.p2),
        "supply": scaling(link.supply), "spool_full_scale": link.spool_full_scale,
        "sync_counter_overflow": link.sync_counter_overflow,
        "written": [list(w) for w in link.written],
        "sync_produced_here": sync_produced_here,
        "heartbeat_produced_here": heartbeat_produced_here}, indent=1)


def link_from_json(text: str) -> tuple[ValveLink, bool, bool]:
    """The link, whether the SYNC and whether the master's heartbeat were produced here
    (logs before several valves per service: always)."""
    d = json.loads(text)

    def scaling(v: list[int] | None) -> co.Scaling | None:
        return None if v is None else co.Scaling(int(v[0]), int(v[1]))

    position, p1, p2 = scaling(d["position"]), scaling(d["p1"]), scaling(d["p2"])
    assert position is not None and p1 is not None and p2 is not None
    link = ValveLink(node_id=int(d["node_id"]), tpdo1=_layout(d["tpdo1"]),
                     tpdo2=_layout(d["tpdo2"]), rpdo=_layout(d["rpdo"]), position=position,
                     p1=p1, p2=p2, supply=scaling(d["supply"]),
                     spool_full_scale=int(d["spool_full_scale"]),
                     sync_counter_overflow=int(d["sync_counter_overflow"]),
                     # logs before the DCF attachment carry no downloads
                     written=tuple((int(i), int(s), int(v)) for i, s, v in d.get("written", ())))
    return link, bool(d["sync_produced_here"]), bool(d.get("heartbeat_produced_here", True))


def _signals(layout: co.PdoLayout, link: ValveLink) -> list[str]:
    lines = []
    start = 0
    scalings = {"position": link.position, "p1": link.p1, "p2": link.p2, "supply": link.supply}
    for entry, code in zip(layout.entries, layout.struct.format.lstrip("<"), strict=True):
        bits = 8 * struct.calcsize(code)
        signed = code.islower()
        name, how, unit = _NAMES.get(entry, (f"Object{entry[0]:04X}_{entry[1]}", 1.0, ""))
        if how is None:
            scale = 1.0 / link.spool_full_scale
        elif isinstance(how, str):
            s = scalings[how]
            scale = s.factor if s is not None else 1.0
        else:
            scale = how
        lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
        lines.append(f' SG_ {name} : {start}|{bits}@1{"-" if signed else "+"} ({scale:.10g},0) '
                     f'[{lo * scale:.10g}|{hi * scale:.10g}] "{unit}" SERVICE')
        start += bits
    return lines


def canopen_dbc_text(link: ValveLink) -> str:
    """A DBC of this valve's CANopen frames."""
    nid = link.node_id
    sync_len = 1 if link.sync_counter_overflow else 0
    msgs = [
        (co.NMT_COB_ID, "CO_NMT", 2, "SERVICE",
         [' SG_ Command : 0|8@1+ (1,0) [0|255] "" VALVE_NODE',
          ' SG_ NodeId : 8|8@1+ (1,0) [0|127] "" VALVE_NODE']),
        (co.SYNC_COB_ID, "CO_SYNC", sync_len, "SERVICE",
         [' SG_ Counter : 0|8@1+ (1,0) [0|240] "" VALVE_NODE'] if sync_len else []),
        (co.EMCY_BASE + nid, "CO_EMCY", 8, "VALVE_NODE",
         [' SG_ ErrorCode : 0|16@1+ (1,0) [0|65535] "" SERVICE',
          ' SG_ ErrorRegister : 16|8@1+ (1,0) [0|255] "" SERVICE']),
        (co.TPDO1_BASE + nid, "CO_TPDO1", link.tpdo1.struct.size, "VALVE_NODE",
         _signals(link.tpdo1, link)),
        (co.TPDO2_BASE + nid, "CO_TPDO2", link.tpdo2.struct.size, "VALVE_NODE",
         _signals(link.tpdo2, link)),
        (co.RPDO1_BASE + nid, "CO_RPDO1", link.rpdo.struct.size, "SERVICE",
         _signals(link.rpdo, link)),
        (co.HEARTBEAT_BASE + nid, "CO_HEARTBEAT", 1, "VALVE_NODE",
         [' SG_ NmtState : 0|7@1+ (1,0) [0|127] "" SERVICE']),
    ]
    if link.supply is not None:
        msgs.append((co.TPDO3_BASE + nid, "CO_TPDO3", 4, "VALVE_NODE",
                     _signals(co.PdoLayout(((co.SUPPLY_ACTUAL, 1),), struct.Struct("<i")),
                              link)))
    text = ['VERSION ""', "", "NS_ :", "", "BS_:", "", "BU_: VALVE_NODE SERVICE", ""]
    for cid, name, size, sender, sigs in msgs:
        text.append(f"BO_ {cid} {name}: {size} {sender}")
        text += sigs
        text.append("")
    return "\n".join(text) + "\n"


def decoding_dbc_text(profile_dbc_text: str, link: ValveLink) -> str:
    """The DBC the writer decodes with: the service's messages and this valve's CANopen
    frames (the DBC profile's node messages on the same identifiers left out)."""
    base = cantools.database.load_string(profile_dbc_text, "dbc", strict=True)
    extra = cantools.database.load_string(canopen_dbc_text(link), "dbc", strict=True)
    assert isinstance(base, Database) and isinstance(extra, Database)
    taken = {m.frame_id for m in extra.messages}
    kept = [m for m in base.messages if m.frame_id not in taken]
    db = Database(messages=kept + list(extra.messages), nodes=base.nodes,
                  version=base.version, dbc_specifics=base.dbc)
    db.refresh()
    return db.as_dbc_string()


def log_extension(cfg: ServiceConfig, device: CiA408Device, profile_dbc_text: str) -> LogExtension:
    """What a CiA 408 log adds (module doc): the link of ``device`` with which axis
    produced the SYNC and the master heartbeat, the dictionary, the DCF, the decoding."""
    link = device.link
    dictionary = cfg.device.dictionary or co.EDS_PATH
    return LogExtension(
        metadata={"device_profile": "cia408"},
        attachments=[
            (LINK_ATTACHMENT, "application/json",
             link_json(link, device.sync_produced_here, device.heartbeat_produced_here).encode()),
            (EDS_ATTACHMENT, "text/plain", Path(dictionary).read_bytes()),
            (DCF_ATTACHMENT, "text/plain", dcf_text(link, dictionary).encode()),
        ],
        decoding_dbc_text=decoding_dbc_text(profile_dbc_text, link))


def device_from_log(cfg: ServiceConfig, attachments: dict[str, bytes],
                    source: str, codec: Codec | None = None) -> CiA408Device:
    """The device port a CiA 408 log was recorded with (its link attachment); ``codec``: the
    log's DBC codec (its MACHINE_STATUS, if it has one, is received as it was)."""
    from dbc.config_io import ConfigError

    raw = attachments.get(LINK_ATTACHMENT)
    if raw is None:
        raise ConfigError(source, LINK_ATTACHMENT,
                          "a cia408 log without the link its boot established")
    link, sync_here, heartbeat_here = link_from_json(raw.decode())
    return CiA408Device.from_config(link, cfg, sync_produced_here=sync_here,
                                    heartbeat_produced_here=heartbeat_here, codec=codec)
