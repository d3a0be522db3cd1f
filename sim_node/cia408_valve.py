"""The simulated CiA 408 servovalve (pure): our plant behind a CANopen object dictionary
(``dbc/ehfdi_valve.eds``), frames in, frames out, time passed in.

CANopen's mechanics are the ``canopen`` package's: its :class:`canopen.LocalNode` serves
SDO and keeps the NMT state, its EMCY producer formats emergencies. They run here on a
network that collects what they send (:class:`FrameNetwork`) instead of writing to a bus,
so the valve is a state machine its runtime (``sim_node/cia408_runtime.py``) or a test
steps with explicit time, like the DBC node. ``canopen`` sends no TPDO on SYNC (its
``LocalNode`` does not implement it): the valve builds its PDOs itself from the mapping
objects of its dictionary.

One SYNC cycle (the master's SYNC starts it):

1. :meth:`CiA408Valve.handle` of the SYNC applies the RPDO data received since the last
   SYNC (control word and spool setpoint: *one cycle of RPDO latency*, CiA 301's
   synchronous transmission type 1), steps the device state machine and returns TPDO1
   (status word, spool actual value, cylinder position) and TPDO2 (P1, P2) sampled now;
2. frames received during the cycle (RPDO, SDO, NMT) are handled;
3. :meth:`CiA408Valve.end_period` integrates the plant over one plant period with the
   spool setpoint in force (the runtime calls it cycle_s / period_s times per SYNC).

Device state machine (status word bits R M H D, docs/cia408.md): INIT -> DISABLED at boot;
the control word's requests DISABLED / HOLD / ACTIVE are followed while the enable input
(0x2000) is on and no fault is latched; HOLD drives the spool to the hold setpoint
(0x6314), ACTIVE to the bus setpoint (0x6300, only with device mode 1 = bus). A fault
(the spool control-deviation monitor 0x6350-0x6355, an injected device fault, the
master's heartbeat lost per 0x1016) sends an EMCY and goes FAULT_REACTION for one cycle,
then FAULT_HOLD (FAULT_DISABLED if DISABLED was requested); a rising edge of the control
word's R bit, with the cause gone, clears it (EMCY 0x0000) and returns to DISABLED.
PDOs flow only in NMT OPERATIONAL: NMT STOPPED or PRE-OPERATIONAL stops them (and a
master then sees its TPDOs missing).
"""

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import canopen

from dbc import cia408 as co
from sim_node.node import MarkSwitch, SimNode
from sim_node.simulator import Simulator

log = logging.getLogger(__name__)

Frame = tuple[int, bytes]


class _Periodic:
    """A periodic frame canopen asked for (the heartbeat): sent by the valve's own clock."""

    def __init__(self, can_id: int, data: bytes, period_s: float) -> None:
        self.can_id, self.data, self.period_s = can_id, bytes(data), period_s
        self.next_s: float | None = None
        self.stopped = False

    def stop(self) -> None:
        self.stopped = True

    def update(self, data: bytes) -> None:
        self.data = bytes(data)


class FrameNetwork(canopen.Network):
    """A canopen network without a bus: what the stack sends is appended to
    :attr:`outbox`; periodic frames are kept for the owner's clock (:meth:`due`)."""

    def __init__(self) -> None:
        super().__init__(None)
        self.outbox: list[Frame] = []
        self.periodic: list[_Periodic] = []

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        self.outbox.append((can_id, bytes(data)))

    def send_periodic(self, can_id: int, data: bytes, period: float,  # type: ignore[override]
                      remote: bool = False) -> _Periodic:
        task = _Periodic(can_id, data, period)
        self.periodic = [p for p in self.periodic if not p.stopped] + [task]
        return task

    def due(self, t_s: float) -> list[Frame]:
        frames = []
        for p in self.periodic:
            if p.stopped:
                continue
            if p.next_s is None:
                p.next_s = t_s
            if t_s + 1e-9 >= p.next_s:
                frames.append((p.can_id, p.data))
                p.next_s += p.period_s
                if p.next_s <= t_s:
                    p.next_s = t_s + p.period_s
        return frames

    def take(self) -> list[Frame]:
        out, self.outbox = self.outbox, []
        return out


@dataclass(slots=True)
class DeviceFaults:
    """The device's own injectable faults (besides the plant's catalogue)."""

    device_fault: bool = False
    """An internal fault (EMCY 0x5000) that stays until cleared here."""
    heartbeat_stopped: bool = False
    tpdo_drop: bool = False
    """TPDOs are not sent."""
    tpdo_stale: bool = False
    """TPDOs repeat the values of the cycle the fault began (a frozen firmware task)."""
    spool_jammed: float | None = None
    """The spool sticks at this opening [-1, 1], whatever the setpoint."""


@dataclass(slots=True)
class ValveStats:
    syncs: int = 0
    tpdos_sent: int = 0
    rpdos: int = 0
    emcys: int = 0
    resets: int = 0
    boot_ups: int = 0
    emcy_log: list[tuple[float, int]] = field(default_factory=list)
    """(valve time, code) of every EMCY sent."""


@dataclass(frozen=True, slots=True)
class ValvePdos:
    """The valve's PDOs as its own dictionary maps them, their COB-IDs and the
    transducers' scalings."""

    rpdo_id: int
    rpdo: co.PdoLayout
    tpdo1_id: int
    tpdo1: co.PdoLayout
    tpdo2_id: int
    tpdo2: co.PdoLayout
    tpdo3_id: int
    tpdo3: co.PdoLayout
    scalings: dict[int, co.Scaling]

    @classmethod
    def of(cls, od: canopen.ObjectDictionary, node_id: int) -> "ValvePdos":
        return cls(co.RPDO1_BASE + node_id, co.pdo_layout(od, co.RPDO1_MAP),
                   co.TPDO1_BASE + node_id, co.pdo_layout(od, co.TPDO1_MAP),
                   co.TPDO2_BASE + node_id, co.pdo_layout(od, co.TPDO2_MAP),
                   co.TPDO3_BASE + node_id, co.pdo_layout(od, co.TPDO3_MAP),
                   {i: co.scaling_from(od, i) for i in (
                       co.POSITION_ACTUAL, co.P1_ACTUAL, co.P2_ACTUAL, co.SUPPLY_ACTUAL)})


@dataclass(slots=True)
class _Command:
    """The master's command as the valve holds it."""

    control_word: int = 0
    setpoint_raw: int = 0
    pending: tuple[int, int] | None = None
    """The RPDO's data until the next SYNC applies it."""
    last_reset_bit: bool = False


@dataclass(slots=True)
class _Monitors:
    """The standing fault and the monitors that raise one: the spool's control deviation
    and the consumer of the master's heartbeat."""

    fault_code: int | None = None
    reaction_cycles: int = 0
    emcy_sent: set[int] = field(default_factory=set)
    deviation_since_s: float | None = None
    deviation: bool = False
    master_seen_s: float | None = None


@dataclass(slots=True)
class _Transmit:
    """What the TPDOs carry across cycles: the frozen pair (``tpdo_stale``) and the supply
    readings since the last TPDO3."""

    stale: tuple[bytes, bytes] | None = None
    supply_sum_pa: float = 0.0
    supply_readings: int = 0
    syncs_operational: int = 0


class CiA408Valve:
    """The valve's CANopen node and device state machine around one :class:`Simulator`."""

    def __init__(self, sim: Simulator, node_id: int, *, reference_mark_m: float | None = None,
                 eds_path: str | None = None, enable_input: Callable[[], bool] | None = None,
                 injector: SimNode | None = None) -> None:
        """``injector``: a DBC node around the same simulator that takes the project's
        FAULT_INJECT frames (``ehfdi inject``, authenticated as configured) and acks them:
        the plant's catalogue is injectable on this profile as on the DBC one."""
        self.sim = sim
        self.injector = injector
        self._inject_id = injector.codec.frame_id("FAULT_INJECT") if injector else -1
        self.node_id = node_id
        self.od = co.load_dictionary(node_id, eds_path or co.EDS_PATH)
        self.network = FrameNetwork()
        self.node = canopen.LocalNode(node_id, self.od)
        self.network.add_node(self.node)
        self.network.subscribe(co.NMT_COB_ID, self._after_nmt)
        self.node.add_write_callback(self._on_sdo_write)  # type: ignore[no-untyped-call]
        self._enable = enable_input or (lambda: True)
        self._params: dict[tuple[int, int], int] = {}
        self.faults = DeviceFaults()
        self.stats = ValveStats()
        self._pdos = ValvePdos.of(self.od, node_id)
        self.mark = MarkSwitch(reference_mark_m) if reference_mark_m is not None else None
        self._reset_application()
        self.t_s = 0.0

    # --- NMT ------------------------------------------------------------------------
    def _reset_application(self) -> None:
        self.state = co.DeviceState.INIT
        self._cmd = _Command()
        self._mon = _Monitors()
        self._tx = _Transmit()

    def boot(self) -> list[Frame]:
        """Power on: boot-up message, PRE-OPERATIONAL, the heartbeat from 0x1017."""
        self.node.nmt.send_command(co.NMT_RESET_NODE)  # state 0: sends the boot-up message
        self.node.nmt.send_command(co.NMT_PRE_OPERATIONAL)  # starts the heartbeat
        self.state = co.DeviceState.DISABLED
        self.stats.boot_ups += 1
        return self.network.take()

    def _after_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """After canopen's NMT slave took the command: a reset command reboots the node."""
        if len(data) == 2 and data[1] in (0, self.node_id) and data[0] in (
                co.NMT_RESET_NODE, co.NMT_RESET_COMMUNICATION):
            if data[0] == co.NMT_RESET_NODE:
                self.node.data_store.clear()  # application values back to the EDS defaults
                self._params.clear()
            self.node.nmt.stop_heartbeat()  # type: ignore[no-untyped-call]
            self._reset_application()
            self.stats.resets += 1
            frames = self.boot()  # (boot takes the outbox: extend the new one after it)
            self.network.outbox.extend(frames)

    @property
    def nmt_state(self) -> str:
        return self.node.nmt.state

    @property
    def sync_window_s(self) -> float | None:
        """0x1007, the synchronous window the master set (None: 0, or no such object)."""
        if co.SYNC_WINDOW not in self.od:
            return None
        us = self._param(co.SYNC_WINDOW)
        return us / 1e6 if us else None

    def _param(self, index: int, sub: int | None = None) -> int:
        """An integer object's value, cached until an SDO write or a reset changes it (the
        cycle reads a dozen parameters: through canopen's accessors each costs ~10 us)."""
        key = (index, sub or 0)
        value = self._params.get(key)
        if value is None:
            value = self._params[key] = co.sdo_value(self.node.sdo, index, sub)
        return value

    def _on_sdo_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        self._params.pop((index, subindex), None)
        if index == co.CONTROL_WORD:
            self._cmd.pending = (int.from_bytes(data, "little"), self._cmd.setpoint_raw)

    # --- frames ------------------------------------------------------------------------
    def handle(self, t_s: float, can_id: int, data: bytes, *, answer: bool = True) -> list[Frame]:
        """One received frame at valve time ``t_s``; returns the frames to send.
        ``answer`` False: a SYNC runs its cycle without the TPDOs (their answer would come
        too late, sim_node/cia408_runtime.py), as when they are dropped."""
        self.t_s = t_s
        if can_id == co.SYNC_COB_ID:
            return self._on_sync(t_s, answer)
        if can_id == self._inject_id and self.injector is not None:
            return self.injector.handle(can_id, data)
        if can_id == self._pdos.rpdo_id:
            if self.nmt_state == "OPERATIONAL" and len(data) == self._pdos.rpdo.struct.size:
                self._cmd.pending = self._pdos.rpdo.unpack(data)  # type: ignore[assignment]
                self.stats.rpdos += 1
            return []
        if can_id == co.HEARTBEAT_BASE + self._consumed_id():
            self._mon.master_seen_s = t_s
            return []
        self.network.notify(can_id, bytearray(data), t_s)
        return self.network.take()

    def tick(self, t_s: float) -> list[Frame]:
        """Time passing at valve time ``t_s``: the heartbeat when due, the consumer check."""
        self.t_s = t_s
        frames = [] if self.faults.heartbeat_stopped else self.network.due(t_s)
        limit = self._consumer_time_s()
        if (limit is not None and self._mon.master_seen_s is not None
                and t_s - self._mon.master_seen_s > limit and self._mon.fault_code is None):
            self._raise_fault(co.EMCY_HEARTBEAT_CONSUMER)
        elif self._mon.fault_code is not None:
            self._send_emcy()  # (a fault raised while STOPPED: due once it is left)
        return frames + self.network.take()

    def _consumed_id(self) -> int:
        word = self._param(co.CONSUMER_HEARTBEAT, 1)
        return (word >> 16) & 0x7F if word else -1

    def _consumer_time_s(self) -> float | None:
        word = self._param(co.CONSUMER_HEARTBEAT, 1)
        return (word & 0xFFFF) / 1e3 if word & 0xFFFF else None

    # --- the SYNC cycle ------------------------------------------------------------
    def _on_sync(self, t_s: float, answer: bool = True) -> list[Frame]:
        self.stats.syncs += 1
        if self.nmt_state != "OPERATIONAL":
            return self.network.take()
        if self._cmd.pending is not None:
            self._cmd.control_word, self._cmd.setpoint_raw = self._cmd.pending
            self._cmd.pending = None
        self._step_state_machine()
        frames = self.network.take()
        if self.faults.tpdo_drop or not answer:
            return frames
        tp1, tp2 = self._tpdo_data()
        if self.faults.tpdo_stale:
            if self._tx.stale is None:
                self._tx.stale = (tp1, tp2)
            tp1, tp2 = self._tx.stale
        else:
            self._tx.stale = None
        self.stats.tpdos_sent += 2
        frames += [(self._pdos.tpdo1_id, tp1), (self._pdos.tpdo2_id, tp2)]
        supply = self._supply_tpdo()
        if supply is not None:
            frames.append(supply)
        return frames

    def _supply_tpdo(self) -> Frame | None:
        """TPDO3 every n-th SYNC (its transmission type n, CiA 301's "synchronous, every
        n-th SYNC"): the supply transducer's mean reading since the last one, which
        averages the pump ripple out (as the DBC node's SUPPLY_DATA does)."""
        every = self._param(co.TPDO3_COMM, 2)
        if not 1 <= every <= 240:
            return None
        self._tx.supply_sum_pa += self.sim.supply_reading_pa()
        self._tx.supply_readings += 1
        self._tx.syncs_operational += 1
        if (self._tx.syncs_operational - 1) % every:
            return None
        mean = self._tx.supply_sum_pa / self._tx.supply_readings
        self._tx.supply_sum_pa, self._tx.supply_readings = 0.0, 0
        self.stats.tpdos_sent += 1
        return self._pdos.tpdo3_id, self._pdos.tpdo3.pack(self._pdos.scalings[co.SUPPLY_ACTUAL].raw(mean))

    def _tpdo_data(self) -> tuple[bytes, bytes]:
        reading = self.sim.measure()
        values = {
            (co.STATUS_WORD, 0): co.status_word(
                self.state, self._mon.deviation,
                self.mark is not None and self.mark.passed(self.sim.state.position_m)),
            (co.SPOOL_ACTUAL, 1): co.spool_raw(self.spool_actual()),
            (co.POSITION_ACTUAL, 1): self._pdos.scalings[co.POSITION_ACTUAL].raw(reading.position_m),
            (co.P1_ACTUAL, 1): self._pdos.scalings[co.P1_ACTUAL].raw(reading.p1_pa),
            (co.P2_ACTUAL, 1): self._pdos.scalings[co.P2_ACTUAL].raw(reading.p2_pa),
        }
        return (self._pdos.tpdo1.pack(*(values[e] for e in self._pdos.tpdo1.entries)),
                self._pdos.tpdo2.pack(*(values[e] for e in self._pdos.tpdo2.entries)))

    def _step_state_machine(self) -> None:
        cw = self._cmd.control_word
        reset_edge = bool(cw & co.BIT_R) and not self._cmd.last_reset_bit
        self._cmd.last_reset_bit = bool(cw & co.BIT_R)
        if self.faults.device_fault and self._mon.fault_code is None:
            self._raise_fault(co.EMCY_DEVICE_HARDWARE)
        if self._mon.fault_code is not None:
            if reset_edge and self._cause_gone():
                log.info("valve %d: fault 0x%04X reset", self.node_id, self._mon.fault_code)
                self._mon.fault_code = None
                self._mon.emcy_sent.clear()
                self._mon.deviation = False
                self._mon.deviation_since_s = None
                self.node.emcy.reset()
                self.node.data_store.setdefault(co.ERROR_REGISTER, {})[0] = b"\x00"
                self.state = co.DeviceState.DISABLED
                return
            if self.state is co.DeviceState.FAULT_REACTION and self._mon.reaction_cycles > 0:
                self._mon.reaction_cycles -= 1
                return
            want = co.requested(cw)
            self.state = (co.DeviceState.FAULT_DISABLED if want is co.Request.DISABLED
                          else co.DeviceState.FAULT_HOLD)
            return
        want = co.requested(cw)
        if not self._enable():
            want = co.Request.DISABLED
        self.state = {co.Request.DISABLED: co.DeviceState.DISABLED,
                      co.Request.HOLD: co.DeviceState.HOLD,
                      co.Request.ACTIVE: co.DeviceState.ACTIVE}[want]

    def _cause_gone(self) -> bool:
        code = self._mon.fault_code
        if code == co.EMCY_DEVICE_HARDWARE:
            return not self.faults.device_fault
        if code == co.EMCY_SPOOL_CONTROL_DEVIATION:
            return self.faults.spool_jammed is None
        return True

    def _raise_fault(self, code: int) -> None:
        self._mon.fault_code = code
        self.state = co.DeviceState.FAULT_REACTION
        self._mon.reaction_cycles = 1
        self.node.data_store.setdefault(co.ERROR_REGISTER, {})[0] = bytes(
            [co.ERROR_REGISTER_GENERIC])
        self._send_emcy()
        log.warning("valve %d: fault 0x%04X at t=%.3f s", self.node_id, code, self.t_s)

    def _send_emcy(self) -> None:
        """The standing fault's EMCY, once; not in NMT STOPPED (CiA 301: only NMT and the
        heartbeat run there): a fault raised there is sent when the valve leaves it."""
        code = self._mon.fault_code
        if code is not None and code not in self._mon.emcy_sent and self.nmt_state != "STOPPED":
            self._mon.emcy_sent.add(code)
            self.node.emcy.send(code, co.ERROR_REGISTER_GENERIC)
            self.stats.emcys += 1
            self.stats.emcy_log.append((self.t_s, code))

    def _monitor_deviation(self, t_s: float) -> None:
        """0x6350-0x6355: the spool's control deviation outside its band for longer than
        the delay time raises the control-deviation fault (status bit 11 while outside)."""
        dev = co.spool_raw(self.spool_demand()) - co.spool_raw(self.spool_actual())
        self.node.data_store.setdefault(co.SPOOL_DEVIATION, {})[0] = int(
            max(-32768, min(32767, dev))).to_bytes(2, "little", signed=True)
        if not self._param(co.SPOOL_MONITORING_TYPE):
            self._mon.deviation = False
            return
        low = self._param(co.SPOOL_MONITORING_LOWER)
        outside = not low <= dev <= self._param(co.SPOOL_MONITORING_UPPER)
        if not outside:
            self._mon.deviation_since_s = None
            self._mon.deviation = False
            return
        if self._mon.deviation_since_s is None:
            self._mon.deviation_since_s = t_s
        delay_s = self._param(co.SPOOL_MONITORING_DELAY_MS) / 1e3
        if t_s - self._mon.deviation_since_s + 1e-9 >= delay_s:
            self._mon.deviation = True
            if self._mon.fault_code is None:
                self._raise_fault(co.EMCY_SPOOL_CONTROL_DEVIATION)

    # --- the plant ------------------------------------------------------------------
    def spool_demand(self) -> float:
        """The spool opening the valve's electronics demand now [-1, 1]."""
        st = self.state
        if st is co.DeviceState.ACTIVE and self._param(co.DEVICE_MODE) == co.DEVICE_MODE_BUS:
            return co.spool_fraction(self._cmd.setpoint_raw)
        if st in (co.DeviceState.HOLD, co.DeviceState.FAULT_HOLD, co.DeviceState.ACTIVE):
            return co.spool_fraction(self._param(co.SPOOL_HOLD_SETPOINT, 1))
        return 0.0  # DISABLED, FAULT_DISABLED, FAULT_REACTION, INIT: spool to its centre

    def spool_actual(self) -> float:
        """The spool's opening [-1, 1] (the plant's valve state)."""
        jam = self.faults.spool_jammed
        if jam is not None:
            return jam
        return float(self.sim.state.spool)

    def end_period(self) -> float:
        """Integrate the plant over one plant period with the demand in force; returns it."""
        jam = self.faults.spool_jammed
        u = jam if jam is not None else self.spool_demand()
        if not math.isfinite(u):
            u = 0.0
        self.sim.step(u)
        if self.nmt_state == "OPERATIONAL":
            # the electronics monitor at their own rate, not at SYNC: sampled only just
            # after a new setpoint, the deviation would be the setpoint's step every time
            self._monitor_deviation(self.sim.t_s)
        return u
