"""The CiA 408 valve's boot sequence, by ``canopen``'s master objects (NMT, SDO client)
on a :class:`canopen.Network`: a bus with its notifier for a live valve, or an in-process
link to the simulated one (:class:`LinkedNetwork`). Runs once, before the cycle starts.

The sequence (docs/cia408.md):

1. NMT reset node, then wait for the boot-up message (heartbeat state 0);
2. identity: 0x1000's low 16 bits must be 408, and 0x1018 vendor id / product code must
   equal the dictionary's (the DCF names the valve the service was configured for);
3. configuration download by SDO, each value read back: first every ParameterValue of a
   DCF given as the dictionary (integer objects the dictionary marks writable, in index
   order: the commissioning values a CANopen tool or ``valve_configuration.dcf`` of an
   earlier log holds), then what the service itself sets: device mode 1 (bus), control mode
   (spool closed loop), the valve's heartbeat producer time, its consumer time for the
   master's heartbeat, the SYNC counter overflow, the synchronous window (0x1007, if the
   dictionary has it); the TPDOs' and the RPDO's transmission type 1 (synchronous);
4. the PDO maps read from the valve (0x1600, 0x1A00, 0x1A01) and the transducers' units and
   prefixes (0x6210-0x6212 sub 2, 3), which fix the scaling the service decodes with;
5. NMT start (OPERATIONAL). The control word's DISABLED -> HOLD -> ACTIVE walk, each state
   checked in the status word, is the device port's, on the cycles that follow.

Any step that fails raises :class:`BootError` with a one-line reason.
"""

import logging
import threading
from collections.abc import Callable
from typing import Any

import can
import canopen
from canopen.sdo.exceptions import SdoError

from dbc import cia408 as co
from service.cia408_device import ValveLink
from service.config import DeviceConfig

log = logging.getLogger(__name__)

Frame = tuple[int, bytes]


class BootError(RuntimeError):
    """The valve could not be brought up as configured (one-line reason)."""


class LinkedNetwork(canopen.Network):
    """A canopen network whose frames go straight to an in-process peer (``deliver`` takes
    a frame and returns the peer's answers, which are fed back in at once)."""

    def __init__(self, deliver: Callable[[int, bytes], list[Frame]]) -> None:
        super().__init__(None)
        self._deliver = deliver
        self.log: list[tuple[str, Frame]] = []
        """Every frame in the order it crossed, with its sender ("master" or "peer")."""

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        frame = (can_id, bytes(data))
        self.log.append(("master", frame))
        for answer in self._deliver(*frame):
            self.log.append(("peer", answer))
            self.notify(answer[0], bytearray(answer[1]), 0.0)


def boot_on_bus(bus: "can.BusABC", settings: DeviceConfig) -> ValveLink:
    """The boot sequence on a live bus: canopen's network with its own notifier thread for
    the sequence only; the bus is the caller's again when this returns."""
    network = canopen.Network(bus)
    notifier = can.Notifier(bus, network.listeners, 0.05)
    network.notifier = notifier
    try:
        return boot_valve(network, settings)
    finally:
        notifier.stop()
        network.notifier = None


def sync_messages(overflow: int) -> list[can.Message]:
    """The SYNC frames a periodic task cycles through: the counter 1..overflow (CiA 301,
    0x1019), or one frame without a counter."""
    if not overflow:
        return [can.Message(arbitration_id=co.SYNC_COB_ID, data=b"", is_extended_id=False)]
    return [can.Message(arbitration_id=co.SYNC_COB_ID, data=bytes([c]), is_extended_id=False)
            for c in range(1, overflow + 1)]


def start_sync(bus: "can.BusABC", settings: DeviceConfig) -> "can.broadcastmanager.CyclicSendTaskABC":
    """The SYNC producer: python-can's ``send_periodic`` on ``bus`` (on SocketCAN the
    kernel's broadcast manager sends it, off the interpreter; elsewhere a python-can
    thread). ``bus`` is a handle of its own, so the service's receiving handle sees the
    SYNCs as any node does and starts its cycles on them."""
    return bus.send_periodic(sync_messages(settings.sync_counter_overflow), settings.cycle_s)


def nmt_stop(node_id: int) -> tuple[int, bytes]:
    return co.NMT_COB_ID, bytes([co.NMT_STOP, node_id])


def _write_checked(node: canopen.RemoteNode, index: int, sub: int | None, value: int,
                   written: list[tuple[int, int, int]]) -> None:
    obj: Any = node.sdo[index]
    var = obj if sub is None else obj[sub]
    var.raw = value
    back = var.raw
    if back != value:
        raise BootError(f"0x{index:04X}{'' if sub is None else f'.{sub}'} read back {back}, "
                        f"wrote {value}")
    written.append((index, sub or 0, value))


def parameter_values(od: canopen.ObjectDictionary) -> list[tuple[int, int | None, int]]:
    """(index, subindex or None, value) of each writable integer object that carries a
    ParameterValue (a DCF's configured values; an EDS has none), in index order."""
    out: list[tuple[int, int | None, int]] = []
    for index in od:
        obj: Any = od[index]
        nested = isinstance(obj, canopen.objectdictionary.ODRecord | canopen.objectdictionary.ODArray)
        for var in (obj[sub] for sub in obj) if nested else (obj,):
            value = getattr(var, "value", None)
            if isinstance(value, int) and not isinstance(value, bool) and var.writable:
                out.append((index, var.subindex if nested else None, value))
    return out


def boot_valve(network: canopen.Network, settings: DeviceConfig) -> ValveLink:
    """Bring the valve at ``settings.node_id`` up (steps in the module doc); returns what
    the cycle needs. Raises BootError."""
    nid = settings.node_id
    dictionary = settings.dictionary or str(co.EDS_PATH)
    try:
        od = co.load_dictionary(nid, dictionary)
    except (OSError, ValueError) as exc:
        raise BootError(f"dictionary {dictionary}: {exc}") from exc
    node = canopen.RemoteNode(nid, od)
    network.add_node(node)
    node.sdo.RESPONSE_TIMEOUT = settings.sdo_timeout_s
    try:
        _reset(node, settings)
        _check_identity(node, od, dictionary)
        written, supply = _configure(node, od, settings)
        layouts, scalings, full_scale = _read_maps(node, od)
        node.nmt.send_command(co.NMT_START)
    except SdoError as exc:
        raise BootError(f"node {nid}: SDO {exc}") from exc
    except ValueError as exc:
        raise BootError(f"node {nid}: {exc}") from exc
    finally:
        network.nodes.pop(nid, None)
    try:
        link = ValveLink(node_id=nid, tpdo1=layouts[0], tpdo2=layouts[1], rpdo=layouts[2],
                         position=scalings[0], p1=scalings[1], p2=scalings[2], supply=supply,
                         spool_full_scale=full_scale,
                         sync_counter_overflow=settings.sync_counter_overflow,
                         written=tuple(written))
        _check_maps(link)
    except ValueError as exc:
        raise BootError(f"node {nid}: {exc}") from exc
    log.info("valve %d up: TPDO1 %s, TPDO2 %s, RPDO %s, position %s", nid, link.tpdo1.entries,
             link.tpdo2.entries, link.rpdo.entries, link.position.describe())
    return link


def _reset(node: canopen.RemoteNode, settings: DeviceConfig) -> None:
    """Step 1: NMT reset node, then the boot-up message."""
    booted = threading.Event()
    node.nmt.add_heartbeat_callback(lambda state: booted.set() if state == co.HB_BOOTUP else None)
    node.nmt.send_command(co.NMT_RESET_NODE)
    if not booted.wait(settings.boot_timeout_s):
        raise BootError(f"node {node.id}: no boot-up message within {settings.boot_timeout_s} "
                        "s of the NMT reset (wrong node id, bit rate or wiring?)")


def _check_identity(node: canopen.RemoteNode, od: canopen.ObjectDictionary,
                    dictionary: str) -> None:
    """Step 2: a CiA 408 device, the vendor and product of the dictionary."""
    nid = node.id
    device_type = co.sdo_value(node.sdo, co.DEVICE_TYPE)
    if device_type & 0xFFFF != co.DEVICE_PROFILE:
        raise BootError(f"node {nid}: device type 0x{device_type:08X} is not a CiA 408 "
                        "device (low 16 bits must be 408)")
    for sub, name in ((1, "vendor id"), (2, "product code")):
        want, got = co.od_default(od, co.IDENTITY, sub), co.sdo_value(node.sdo, co.IDENTITY, sub)
        if got != want:
            raise BootError(f"node {nid}: identity {name} 0x{got:08X} differs from the "
                            f"dictionary's 0x{want:08X} ({dictionary})")


def _configure(node: canopen.RemoteNode, od: canopen.ObjectDictionary,
               settings: DeviceConfig) -> tuple[list[tuple[int, int, int]], co.Scaling | None]:
    """Step 3: the DCF's values, then the service's own, each read back; what was written
    and the supply transducer's scaling (None: no TPDO3)."""
    written: list[tuple[int, int, int]] = []
    for index, subindex, value in parameter_values(od):
        _write_checked(node, index, subindex, value, written)
    _write_checked(node, co.DEVICE_MODE, None, co.DEVICE_MODE_BUS, written)
    _write_checked(node, co.CONTROL_MODE, None, co.CONTROL_MODE_SPOOL_CLOSED_LOOP, written)
    _write_checked(node, co.PRODUCER_HEARTBEAT, None, settings.valve_heartbeat_ms, written)
    consumer = ((settings.master_node_id << 16) | 2 * settings.master_heartbeat_ms
                if settings.master_heartbeat_ms else 0)
    _write_checked(node, co.CONSUMER_HEARTBEAT, 1, consumer, written)
    _write_checked(node, co.SYNC_COUNTER_OVERFLOW, None, settings.sync_counter_overflow,
                   written)
    if co.SYNC_WINDOW in od:
        _write_checked(node, co.SYNC_WINDOW, None,
                       round(settings.sync_window_fraction * settings.cycle_s * 1e6), written)
    for comm in (co.RPDO1_COMM, co.TPDO1_COMM, co.TPDO2_COMM):
        _write_checked(node, comm, 2, 1, written)
    if not settings.supply_every_cycles:
        _write_checked(node, co.TPDO3_COMM, 2, 0xFF, written)  # event-driven: never sent
        return written, None
    _write_checked(node, co.TPDO3_COMM, 2, settings.supply_every_cycles, written)
    supply = co.Scaling(co.sdo_value(node.sdo, co.SUPPLY_ACTUAL, 2),
                        co.sdo_value(node.sdo, co.SUPPLY_ACTUAL, 3))
    if supply.unit != co.UNIT_PASCAL:
        raise BootError(f"node {node.id}: the supply transducer reports unit "
                        f"0x{supply.unit:02X}, expected 0x{co.UNIT_PASCAL:02X}")
    return written, supply


def _read_maps(node: canopen.RemoteNode, od: canopen.ObjectDictionary
               ) -> tuple[list[co.PdoLayout], list[co.Scaling], int]:
    """Step 4: the PDO maps (TPDO1, TPDO2, RPDO1), the transducers' scalings (position,
    P1, P2) and the spool's full scale, as the valve reports them."""
    layouts = []
    for mapping in (co.TPDO1_MAP, co.TPDO2_MAP, co.RPDO1_MAP):
        count = co.sdo_value(node.sdo, mapping, 0)
        words = tuple(co.sdo_value(node.sdo, mapping, i) for i in range(1, count + 1))
        layouts.append(co.pdo_layout(od, mapping, words))
    scalings = [co.Scaling(co.sdo_value(node.sdo, i, 2), co.sdo_value(node.sdo, i, 3))
                for i in (co.POSITION_ACTUAL, co.P1_ACTUAL, co.P2_ACTUAL)]
    for s, unit, what in zip(scalings, (co.UNIT_METRE, co.UNIT_PASCAL, co.UNIT_PASCAL),
                             ("position", "P1", "P2"), strict=True):
        if s.unit != unit:
            raise BootError(f"node {node.id}: the {what} transducer reports unit "
                            f"0x{s.unit:02X}, expected 0x{unit:02X}")
    return layouts, scalings, co.sdo_value(node.sdo, co.SPOOL_REFERENCE)


def _check_maps(link: ValveLink) -> None:
    """The maps carry every object the cycle needs."""
    needed: tuple[tuple[co.PdoLayout, set[tuple[int, int]]], ...] = (
        (link.tpdo1, {(co.STATUS_WORD, 0), (co.SPOOL_ACTUAL, 1), (co.POSITION_ACTUAL, 1)}),
        (link.tpdo2, {(co.P1_ACTUAL, 1), (co.P2_ACTUAL, 1)}),
        (link.rpdo, {(co.CONTROL_WORD, 0), (co.SPOOL_SETPOINT, 1)}))
    for layout, entries in needed:
        if not entries <= set(layout.entries):
            raise BootError(f"node {link.node_id}: PDO map {layout.entries} lacks "
                            f"{sorted(entries - set(layout.entries))}")
