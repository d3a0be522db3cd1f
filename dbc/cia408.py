"""The CiA 408 device profile's contract: the objects, the device state machine's words,
the scaling and the PDO layouts that the simulated valve (``sim_node/cia408_valve.py``) and
the service's profile (``service/cia408_device.py``) share. docs/cia408.md explains them.

The object dictionary is the EDS shipped beside this module (``dbc/ehfdi_valve.eds``),
parsed by the ``canopen`` package; the PDO layouts are read from its mapping objects
(0x1600, 0x1A00, 0x1A01), not written out a second time here.
"""

from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path
from struct import Struct
from typing import Any, Final

import canopen
from canopen.objectdictionary import ObjectDictionary

EDS_PATH: Final = Path(__file__).with_name("ehfdi_valve.eds")

DEVICE_PROFILE: Final = 408
"""The low 16 bits of 0x1000 (device type) of a CiA 408 device."""

# --- objects ---------------------------------------------------------------------
DEVICE_TYPE = 0x1000
ERROR_REGISTER = 0x1001
IDENTITY = 0x1018
SYNC_COUNTER_OVERFLOW = 0x1019
SYNC_WINDOW = 0x1007  # synchronous window length [us]; 0: no window
CONSUMER_HEARTBEAT = 0x1016
PRODUCER_HEARTBEAT = 0x1017
RPDO1_COMM, RPDO1_MAP = 0x1400, 0x1600
TPDO1_COMM, TPDO1_MAP = 0x1800, 0x1A00
TPDO2_COMM, TPDO2_MAP = 0x1801, 0x1A01
TPDO3_COMM, TPDO3_MAP = 0x1802, 0x1A02
ENABLE_INPUT = 0x2000
CONTROL_WORD = 0x6040
STATUS_WORD = 0x6041
DEVICE_MODE = 0x6042
CONTROL_MODE = 0x6043
POSITION_ACTUAL = 0x6210
P1_ACTUAL = 0x6211
P2_ACTUAL = 0x6212
SUPPLY_ACTUAL = 0x6213
SPOOL_SETPOINT = 0x6300
SPOOL_ACTUAL = 0x6301
SPOOL_REFERENCE = 0x6311
SPOOL_HOLD_SETPOINT = 0x6314
SPOOL_DEVIATION = 0x6350
SPOOL_MONITORING_TYPE = 0x6351
SPOOL_MONITORING_DELAY_MS = 0x6352
SPOOL_MONITORING_UPPER = 0x6354
SPOOL_MONITORING_LOWER = 0x6355

DEVICE_MODE_BUS = 1
"""0x6042: the setpoint comes from the bus."""
CONTROL_MODE_SPOOL_CLOSED_LOOP = 2
"""0x6043: spool position closed loop (the vendors' numbering differs: read the EDS)."""

# --- COB-IDs (CiA 301 predefined connection set) -----------------------------------
NMT_COB_ID = 0x000
SYNC_COB_ID = 0x080
EMCY_BASE, TPDO1_BASE, RPDO1_BASE, TPDO2_BASE, TPDO3_BASE = 0x080, 0x180, 0x200, 0x280, 0x380
SDO_TX_BASE, SDO_RX_BASE, HEARTBEAT_BASE = 0x580, 0x600, 0x700

# NMT command specifiers (CiA 301)
NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL, NMT_RESET_NODE, NMT_RESET_COMMUNICATION = (
    0x01, 0x02, 0x80, 0x81, 0x82)
# heartbeat states
HB_BOOTUP, HB_STOPPED, HB_OPERATIONAL, HB_PRE_OPERATIONAL = 0x00, 0x04, 0x05, 0x7F

# --- EMCY codes of the simulated valve (CiA 301 classes; vendors' codes differ) ---------
EMCY_NO_ERROR = 0x0000
EMCY_SPOOL_CONTROL_DEVIATION = 0x8301
"""Control monitoring (the class Moog's manual uses for position control monitoring)."""
EMCY_DEVICE_HARDWARE = 0x5000
"""Device hardware (the simulated valve's injected internal fault)."""
EMCY_HEARTBEAT_CONSUMER = 0x8130
"""Life guard / heartbeat error: the master's heartbeat stopped (CiA 301)."""
ERROR_REGISTER_GENERIC = 0x01

# --- device state machine -------------------------------------------------------------
# control word / status word bits
BIT_D, BIT_H, BIT_M, BIT_R = 0x1, 0x2, 0x4, 0x8
BIT_CONTROL_DEVIATION = 1 << 11
BIT_REFERENCE_MARK = 1 << 14
"""Status word bit 14 (manufacturer-specific in CiA 408): the simulated valve's input from
the axis' reference (index) mark switch, set in the cycle after the rod passed it."""


class DeviceState(IntEnum):
    """The CiA 408 device states, valued by their status word bits R M H D."""

    NOT_READY = 0b0000
    INIT = 0b1000
    DISABLED = 0b1001
    HOLD = 0b1011
    ACTIVE = 0b1111
    FAULT_DISABLED = 0b0001
    FAULT_HOLD = 0b0011
    FAULT_REACTION = 0b0111


FAULT_STATES: Final = frozenset({DeviceState.FAULT_DISABLED, DeviceState.FAULT_HOLD,
                                 DeviceState.FAULT_REACTION})

_STATES_BY_BITS = {s.value: s for s in DeviceState}


def state_of(status_word: int) -> DeviceState | None:
    """The device state a status word reports (None: bits that name no state)."""
    return _STATES_BY_BITS.get(status_word & 0xF)


def status_word(state: DeviceState, control_deviation: bool = False,
                reference_mark: bool = False) -> int:
    return (state.value | (BIT_CONTROL_DEVIATION if control_deviation else 0)
            | (BIT_REFERENCE_MARK if reference_mark else 0))


class Request(IntEnum):
    """What a control word asks for (its D, H, M bits)."""

    DISABLED = 0
    HOLD = 1
    ACTIVE = 2


def requested(control_word: int) -> Request:
    """Control word xx1 -> DISABLED, x11 -> HOLD, 111 -> ACTIVE (bits M H D); without D the
    device stays DISABLED."""
    if not control_word & BIT_D or not control_word & BIT_H:
        return Request.DISABLED
    return Request.ACTIVE if control_word & BIT_M else Request.HOLD


def control_word(request: Request, reset: bool = False) -> int:
    """The control word asking for ``request`` (with the fault-reset bit R if ``reset``)."""
    bits = {Request.DISABLED: BIT_D, Request.HOLD: BIT_D | BIT_H,
            Request.ACTIVE: BIT_D | BIT_H | BIT_M}[request]
    return bits | (BIT_R if reset else 0)


# --- scaling -------------------------------------------------------------------------
SPOOL_FULL_SCALE: Final = 16384
"""0x6311: the INT16 value of 100 % spool opening."""


def spool_raw(fraction: float, full_scale: int = SPOOL_FULL_SCALE) -> int:
    """A spool opening in [-1, 1] as the INT16 setpoint (rounded, clamped to the INT16 range)."""
    return max(-32768, min(32767, round(fraction * full_scale)))


def spool_fraction(raw: int, full_scale: int = SPOOL_FULL_SCALE) -> float:
    return raw / full_scale


# CiA 303-2 physical unit codes used here and the decimal prefix (a signed exponent)
UNIT_METRE, UNIT_PASCAL = 0x01, 0x22
_UNIT_NAMES = {UNIT_METRE: "m", UNIT_PASCAL: "Pa"}


@dataclass(frozen=True, slots=True)
class Scaling:
    """An INT32 transducer value's unit and decimal prefix: SI = raw x 10**prefix."""

    unit: int
    prefix: int

    @property
    def factor(self) -> float:
        return 10.0 ** self.prefix

    def si(self, raw: int) -> float:
        return raw * self.factor

    def raw(self, si: float) -> int:
        return max(-(1 << 31), min((1 << 31) - 1, round(si / self.factor)))

    def describe(self) -> str:
        return f"{_UNIT_NAMES.get(self.unit, hex(self.unit))} x 1e{self.prefix}"


# --- PDO layouts -------------------------------------------------------------------
_STRUCT_CODES = {(8, True): "b", (8, False): "B", (16, True): "h", (16, False): "H",
                 (32, True): "i", (32, False): "I"}
_SIGNED_TYPES = {canopen.objectdictionary.INTEGER8, canopen.objectdictionary.INTEGER16,
                 canopen.objectdictionary.INTEGER32}


@dataclass(frozen=True, slots=True)
class PdoLayout:
    """One PDO's mapped objects in order ((index, subindex) each) and its struct (equal
    layouts: equal entries and format)."""

    entries: tuple[tuple[int, int], ...]
    struct: Struct = field(compare=False)
    format: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "format", self.struct.format)

    def pack(self, *values: int) -> bytes:
        return self.struct.pack(*values)

    def unpack(self, data: bytes) -> tuple[int, ...]:
        return self.struct.unpack(data)


def load_dictionary(node_id: int, path: Path | str = EDS_PATH) -> ObjectDictionary:
    """The object dictionary of the EDS/DCF at ``path`` for ``node_id``."""
    if not 1 <= node_id <= 127:
        raise ValueError(f"CANopen node id {node_id} is outside 1..127")
    return canopen.import_od(str(path), node_id)


def pdo_layout(od: ObjectDictionary, mapping_index: int,
               mapped: "tuple[int, ...] | None" = None) -> PdoLayout:
    """The layout of the PDO whose mapping object is ``mapping_index``, from its entries
    (``mapped``: the 32-bit entries as read from a device; default: the dictionary's)."""
    if mapped is None:
        count = od_default(od, mapping_index, 0)
        mapped = tuple(od_default(od, mapping_index, i) for i in range(1, count + 1))
    entries: list[tuple[int, int]] = []
    fmt = "<"
    for word in mapped:
        index, sub, bits = word >> 16, (word >> 8) & 0xFF, word & 0xFF
        obj: Any = od[index]
        var = obj if isinstance(obj, canopen.objectdictionary.ODVariable) else obj[sub]
        code = _STRUCT_CODES.get((bits, var.data_type in _SIGNED_TYPES))
        if code is None:  # (strings, floats, 64-bit integers, bit fields)
            raise ValueError(f"PDO entry 0x{word:08X}: {bits}-bit mapping not supported")
        entries.append((index, sub))
        fmt += code
    layout = PdoLayout(tuple(entries), Struct(fmt))
    if layout.struct.size > 8:
        raise ValueError(f"PDO mapping 0x{mapping_index:04X} needs {layout.struct.size} bytes (max 8)")
    return layout


def scaling_from(od: ObjectDictionary, index: int) -> Scaling:
    """The unit and prefix of transducer value ``index`` (its sub-indices 2 and 3)."""
    return Scaling(od_default(od, index, 2), od_default(od, index, 3))


def od_default(od: ObjectDictionary, index: int, sub: int | None = None) -> int:
    """An integer object's default value in the dictionary."""
    obj: Any = od[index]
    return int((obj if sub is None else obj[sub]).default)


def sdo_value(sdo: Any, index: int, sub: int | None = None) -> int:
    """An integer object's value through an SDO server's or client's accessor (``canopen``
    types its entries as a union of variable, array and record: the caller knows which)."""
    obj = sdo[index]
    return int((obj if sub is None else obj[sub]).raw)
