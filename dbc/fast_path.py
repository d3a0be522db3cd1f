"""The codec's hand-written fast paths: SENSOR_DATA and VALVE_CMD, the two per-sample
messages, by bit arithmetic (byte-identical to cantools, a few us instead of tens). Their
layouts are checked against the DBC (``dbc.signals.FAST_LAYOUTS``); ``dbc/codec.py`` holds
the rules (scaling, ranges, rejections) they follow."""

from collections.abc import Mapping
from typing import TypeAlias

from cantools.database.can import Database

from .e2e import crc8_autosar_profile2
from .messages import ControlWord, NodeState, Rejected, RejectReason, SensorData, ValveCommand
from .signals import FAST_LAYOUTS, SignalSpec, check_fast_layout, enum_table, fast_count, unsigned_field

Buffer: TypeAlias = bytes | bytearray | memoryview


class FastPaths:
    """Encode and decode SENSOR_DATA and VALVE_CMD of one codec's DBC."""

    def __init__(self, db: Database, sigs: Mapping[tuple[str, str], SignalSpec],
                 data_ids: Mapping[str, tuple[int, ...]]) -> None:
        """Check the two fast-path layouts against the DBC ``db`` and cache their limits
        (``sigs``: the codec's signal table, ``data_ids``: its E2E data ids)."""
        for name in FAST_LAYOUTS:
            check_fast_layout(db.get_message_by_name(name))
        s = sigs
        self._sigs = sigs
        self.sensor_id = int(db.get_message_by_name("SENSOR_DATA").frame_id)
        self.command_id = int(db.get_message_by_name("VALVE_CMD").frame_id)
        self._ids_sensor = data_ids["SENSOR_DATA"]
        self._ids_command = data_ids["VALVE_CMD"]
        self._pos = s["SENSOR_DATA", "Position"]
        self._p1 = s["SENSOR_DATA", "P1"]
        self._p2 = s["SENSOR_DATA", "P2"]
        self._spool = s["VALVE_CMD", "SpoolSetpoint"]
        self._states = enum_table(NodeState, s["SENSOR_DATA", "NodeState"])
        self._words = enum_table(ControlWord, s["VALVE_CMD", "ControlWord"])
        pos_div, spool_div = self._pos.reciprocal, self._spool.reciprocal
        if pos_div is None or spool_div is None or self._p1.lo != 0 or self._p2.lo != 0:
            raise ValueError("SENSOR_DATA/VALVE_CMD scaling or range unfit for the fast path")
        # decode constants: (pos lo, pos hi, p1 hi, p2 hi, pos divisor, p scale)
        self._sensor_k = (
            int(self._pos.lo), int(self._pos.hi), int(self._p1.hi), int(self._p2.hi),
            pos_div, float(self._p1.scale),
        )
        self._spool_k = (int(self._spool.lo), int(self._spool.hi), spool_div)

    def encode_sensor(self, m: SensorData) -> bytes:
        """SENSOR_DATA by bit arithmetic: byte-identical to cantools + profile-2 CRC."""
        counter = unsigned_field("SENSOR_DATA.Counter", m.counter, 4)
        state = m.node_state
        if not 0 <= state < 8 or self._states[state] is None:
            raise self._sigs["SENSOR_DATA", "NodeState"].error(state)
        pos = fast_count(self._pos, m.position_m)
        p1 = fast_count(self._p1, m.p1_pa)
        p2 = fast_count(self._p2, m.p2_pa)
        v = (counter << 8 | state << 12 | int(bool(m.reference_mark)) << 15
             | (pos & 0xFFFFF) << 16 | p1 << 36 | p2 << 50)
        crc = crc8_autosar_profile2(v.to_bytes(8, "little"), self._ids_sensor[counter])
        return (v | crc).to_bytes(8, "little")

    def decode_sensor(self, arbitration_id: int, data: Buffer) -> SensorData | Rejected:
        """SENSOR_DATA by bit arithmetic (length already checked)."""
        counter = data[1] & 0x0F
        if data[0] != crc8_autosar_profile2(data, self._ids_sensor[counter]):
            return Rejected(RejectReason.CRC, arbitration_id, "SENSOR_DATA: bad CRC")
        v = int.from_bytes(data, "little")
        state = self._states[(v >> 12) & 0x07]
        pos = (((v >> 16) & 0xFFFFF) ^ 0x80000) - 0x80000  # sign-extend 20 bits
        p1 = (v >> 36) & 0x3FFF
        p2 = v >> 50
        pos_lo, pos_hi, p1_hi, p2_hi, pos_div, p_scale = self._sensor_k
        if state is None or not (pos_lo <= pos <= pos_hi and p1 <= p1_hi and p2 <= p2_hi):
            detail = f"SENSOR_DATA: state={(v >> 12) & 0x07} pos={pos} p1={p1} p2={p2} counts"
            return Rejected(RejectReason.RANGE, arbitration_id, detail)
        return SensorData(counter, state, pos / pos_div, p1 * p_scale, p2 * p_scale,
                          bool(v >> 15 & 1))

    def encode_command(self, m: ValveCommand) -> bytes:
        """VALVE_CMD by bit arithmetic: byte-identical to cantools + profile-2 CRC."""
        counter = unsigned_field("VALVE_CMD.Counter", m.counter, 4)
        sensor_counter = unsigned_field("VALVE_CMD.SensorCounter", m.sensor_counter, 4)
        word = m.control_word
        if not 0 <= word < 16 or self._words[word] is None:
            raise self._sigs["VALVE_CMD", "ControlWord"].error(word)
        spool = fast_count(self._spool, m.spool_setpoint)
        v = counter << 8 | sensor_counter << 12 | word << 16 | (spool & 0xFFFF) << 24
        crc = crc8_autosar_profile2(v.to_bytes(5, "little"), self._ids_command[counter])
        return (v | crc).to_bytes(5, "little")

    def decode_command(self, arbitration_id: int, data: Buffer) -> ValveCommand | Rejected:
        """VALVE_CMD by bit arithmetic (length already checked; bits 20..23 ignored)."""
        counter = data[1] & 0x0F
        if data[0] != crc8_autosar_profile2(data, self._ids_command[counter]):
            return Rejected(RejectReason.CRC, arbitration_id, "VALVE_CMD: bad CRC")
        word = self._words[data[2] & 0x0F]
        spool = ((data[3] | data[4] << 8) ^ 0x8000) - 0x8000  # sign-extend 16 bits
        spool_lo, spool_hi, spool_div = self._spool_k
        if word is None or not spool_lo <= spool <= spool_hi:
            detail = f"VALVE_CMD: control_word={data[2] & 0x0F} spool={spool} counts"
            return Rejected(RejectReason.RANGE, arbitration_id, detail)
        return ValveCommand(counter, data[1] >> 4, word, spool / spool_div)
