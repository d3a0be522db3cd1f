"""The CiA 408 profile of the axis (pure): a CANopen valve with integrated electronics
behind the service's device port (``service/device.py``). docs/cia408.md describes it.

The service is the SYNC producer. Each SYNC n starts a cycle: the valve answers with TPDO1
(status word, spool actual value, cylinder position) and TPDO2 (P1, P2), sampled at the
SYNC; both together are the sample of cycle n, whose periods are the SYNCs since the last
sample times the cycle's periods (the SYNC count is the freshness: PDOs carry no counter).
The command answering it goes out as RPDO1 (control word, spool setpoint) and the valve
applies it at SYNC n+1.

The master side of the device state machine: the control word walks DISABLED -> HOLD ->
ACTIVE, one step per cycle and each only after the status word showed the previous state;
a valve in a FAULT state gets HOLD and stays there until the operator asks for a reset
(:meth:`CiA408Device.request_fault_reset`, a rising edge of the R bit). EMCY frames are
kept with their codes (:attr:`CiA408Device.emergencies`). The valve's heartbeat stopping
for ``heartbeat_timeout_s``, or its NMT state leaving OPERATIONAL, stops the samples: the
service node's sensor timeout then gives the communication-loss reaction of the DBC
profile. A TPDO pair repeating its bytes exactly (``stale_cycles`` cycles running: noisy
transducers never do) is taken for no sample as well.
"""

import logging
import struct
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from dbc import cia408 as co
from dbc.frame import ReceivedFrame
from dbc.messages import RejectCounts
from service.device import AxisSample, DeviceInput, Frame

if TYPE_CHECKING:
    from service.config import ServiceConfig

log = logging.getLogger(__name__)

_NOTHING = DeviceInput(None)
_LOST = DeviceInput(None, True)
_EMCY = struct.Struct("<HB5s")


@dataclass(frozen=True, slots=True)
class ValveLink:
    """What the boot sequence established with the valve (``service/cia408_boot.py``)."""

    node_id: int
    tpdo1: co.PdoLayout
    tpdo2: co.PdoLayout
    rpdo: co.PdoLayout
    position: co.Scaling
    p1: co.Scaling
    p2: co.Scaling
    supply: co.Scaling | None = None
    """The supply transducer's scaling (TPDO3); None: the valve reports no supply pressure."""
    spool_full_scale: int = co.SPOOL_FULL_SCALE
    sync_counter_overflow: int = 0
    """0x1019: 0, the SYNC carries no counter; else it counts 1..overflow."""
    written: tuple[tuple[int, int, int], ...] = ()
    """(index, subindex, value) the boot downloaded and read back, in order: with the
    dictionary, the valve's configuration (a DCF: service/recording/cia408_log.py)."""


@dataclass(frozen=True, slots=True)
class Emergency:
    t_wall_s: float
    code: int
    register: int
    data: bytes


@dataclass(slots=True)
class _Cycle:
    sync: int  # SYNCs sent so far when this cycle began
    tpdo1: bytes | None = None
    tpdo2: bytes | None = None


@dataclass(slots=True)
class _Counts:
    wrong_length: int = 0
    late: int = 0
    stale: int = 0
    missed_cycles: int = 0

    def as_reject_counts(self) -> RejectCounts:
        return RejectCounts(counter=self.late + self.stale, length=self.wrong_length)


@dataclass(slots=True)
class _Heartbeat:
    last_s: float | None = None
    state: int | None = None
    boot_ups: int = 0
    history: list[int] = field(default_factory=list)


class CiA408Device:
    """The CiA 408 valve as the service's device port."""

    def __init__(self, link: ValveLink, *, cycle_s: float = 0.001,
                 heartbeat_timeout_s: float = 0.25, stale_cycles: int = 3,
                 master_node_id: int = 0x7F, master_heartbeat_s: float = 0.1,
                 sync_produced_here: bool = True, heartbeat_produced_here: bool = True) -> None:
        """``sync_produced_here``: :meth:`tick` sends the SYNC (lockstep, tests); False:
        another producer sends it (the runtime's ``send_periodic`` task, the kernel's
        broadcast manager on SocketCAN, or the machine's PLC) and the cycles start at the
        SYNC frames received. ``heartbeat_produced_here``: :meth:`tick` sends the master's
        heartbeat (False: another axis of the same service on this bus sends it; a master
        has one heartbeat, whatever the number of valves)."""
        self.link = link
        self.sync_produced_here = sync_produced_here
        self.cycle_s = cycle_s  # the service's sample period (config: runtime.period_s)
        self._next_sync_s: float | None = None
        self._master_heartbeat = (co.HEARTBEAT_BASE + master_node_id, bytes([co.HB_OPERATIONAL]))
        self.master_heartbeat_s = master_heartbeat_s if heartbeat_produced_here else 0.0
        self.heartbeat_produced_here = heartbeat_produced_here
        self._next_heartbeat_s: float | None = None
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.stale_cycles = stale_cycles
        nid = link.node_id
        self._tpdo1_id, self._tpdo2_id = co.TPDO1_BASE + nid, co.TPDO2_BASE + nid
        self._emcy_id, self._heartbeat_id = co.EMCY_BASE + nid, co.HEARTBEAT_BASE + nid
        self._rpdo_id = co.RPDO1_BASE + nid
        self._tpdo3_id = co.TPDO3_BASE + nid if link.supply is not None else -1
        self._ids = {self._tpdo1_id, self._tpdo2_id, self._tpdo3_id, self._emcy_id,
                     self._heartbeat_id}
        self._i_status = link.tpdo1.entries.index((co.STATUS_WORD, 0))
        self._i_spool = link.tpdo1.entries.index((co.SPOOL_ACTUAL, 1))
        self._i_pos = link.tpdo1.entries.index((co.POSITION_ACTUAL, 1))
        self._i_p1 = link.tpdo2.entries.index((co.P1_ACTUAL, 1))
        self._i_p2 = link.tpdo2.entries.index((co.P2_ACTUAL, 1))
        self._rpdo_order = [link.rpdo.entries.index((co.CONTROL_WORD, 0)),
                            link.rpdo.entries.index((co.SPOOL_SETPOINT, 1))]
        self.counts = _Counts()
        self.heartbeat = _Heartbeat()
        self.emergencies: list[Emergency] = []
        self.state: co.DeviceState | None = None
        """The valve's device state from its last status word."""
        self._syncs = 0
        self._sync_counter = 0
        self._cycle: _Cycle | None = None
        self._last_sample_sync: int | None = None
        self._restart = True
        self._last_pair: tuple[bytes, bytes] | None = None
        self._repeats = 0
        self._reset_requested = False
        self._reset_sent = False

    @classmethod
    def from_config(cls, link: ValveLink, cfg: "ServiceConfig", *,
                    sync_produced_here: bool,
                    heartbeat_produced_here: bool = True) -> "CiA408Device":
        dev = cfg.device
        return cls(link, cycle_s=cfg.device.cycle_s,
                   heartbeat_timeout_s=dev.heartbeat_timeout_s,
                   master_node_id=dev.master_node_id,
                   master_heartbeat_s=dev.master_heartbeat_ms / 1e3,
                   sync_produced_here=sync_produced_here,
                   heartbeat_produced_here=heartbeat_produced_here)

    # --- port ---------------------------------------------------------------------
    @property
    def rejected(self) -> RejectCounts:
        return self.counts.as_reject_counts()

    def frame_ids(self) -> frozenset[int]:
        """The valve's TPDOs, EMCY and heartbeat (what it sends; its node id's COB-IDs)."""
        return frozenset(i for i in self._ids if i >= 0)

    def shared_ids(self) -> frozenset[int]:
        """The SYNC: every valve's cycle starts on it."""
        return frozenset({co.SYNC_COB_ID})

    def peer_in_real_time(self) -> bool:
        """The valve answers the SYNC: its samples follow the service's cycle."""
        return False

    def tick(self, t_wall_s: float) -> list[Frame]:
        """The SYNC when a cycle is due, and the master's heartbeat when due."""
        frames: list[Frame] = []
        if self.sync_produced_here and (
                self._next_sync_s is None or t_wall_s + 1e-9 >= self._next_sync_s):
            frames.append(self.sync_frame())
            nxt = (t_wall_s if self._next_sync_s is None else self._next_sync_s) + self.cycle_s
            self._next_sync_s = nxt if nxt > t_wall_s else t_wall_s + self.cycle_s
        if self.master_heartbeat_s > 0.0 and (
                self._next_heartbeat_s is None or t_wall_s + 1e-9 >= self._next_heartbeat_s):
            frames.append(self._master_heartbeat)
            self._next_heartbeat_s = t_wall_s + self.master_heartbeat_s
        return frames

    def sync_frame(self) -> Frame:
        """The SYNC starting the next cycle (with its counter when 0x1019 asks for one)."""
        overflow = self.link.sync_counter_overflow
        counter = self._sync_counter % overflow + 1 if overflow else None
        self._start_cycle(counter)
        return co.SYNC_COB_ID, b"" if counter is None else bytes([counter])

    def _start_cycle(self, counter: int | None) -> None:
        """A SYNC: the cycle it starts is ``counter - last counter`` (mod the overflow)
        SYNCs after the last one, so a SYNC this side missed still counts its period;
        without a counter, one."""
        if self._cycle is not None and (self._cycle.tpdo1 is None or self._cycle.tpdo2 is None):
            self.counts.missed_cycles += 1
        overflow = self.link.sync_counter_overflow
        step = 1
        if counter is not None and overflow and self._cycle is not None:
            step = (counter - self._sync_counter) % overflow or overflow
        if counter is not None:
            self._sync_counter = counter
        self._syncs += step
        cycle = self._cycle
        if cycle is None:
            self._cycle = _Cycle(self._syncs)
        else:  # one record for every cycle: no allocation per SYNC
            cycle.sync, cycle.tpdo1, cycle.tpdo2 = self._syncs, None, None

    def receive(self, frame: ReceivedFrame) -> DeviceInput | None:
        t_wall_s, arbitration_id, data, is_extended, is_remote, is_error = frame
        if is_extended or is_error or is_remote:
            return None
        if arbitration_id == co.SYNC_COB_ID:
            if not self.sync_produced_here:
                self._start_cycle(data[0] if len(data) == 1 else None)
            return None
        if arbitration_id not in self._ids:
            return None
        if arbitration_id == self._heartbeat_id:
            return self._on_heartbeat(t_wall_s, data)
        if arbitration_id == self._emcy_id:
            return self._on_emcy(t_wall_s, data)
        if arbitration_id == self._tpdo3_id:
            if len(data) != 4 or self.link.supply is None:
                self.counts.wrong_length += 1
                return _NOTHING
            return DeviceInput(None, False,
                               self.link.supply.si(int.from_bytes(data, "little", signed=True)))
        cycle = self._cycle
        if cycle is None:  # before the first SYNC
            self.counts.late += 1
            return _NOTHING
        if arbitration_id == self._tpdo1_id:
            if len(data) != self.link.tpdo1.struct.size:
                self.counts.wrong_length += 1
                return _LOST
            if cycle.tpdo1 is not None:  # a second one in a cycle: late or repeated
                self.counts.late += 1
                return _LOST
            cycle.tpdo1 = bytes(data)
        else:
            if len(data) != self.link.tpdo2.struct.size:
                self.counts.wrong_length += 1
                return _LOST
            if cycle.tpdo2 is not None:
                self.counts.late += 1
                return _LOST
            cycle.tpdo2 = bytes(data)
        if cycle.tpdo1 is None or cycle.tpdo2 is None:
            return _NOTHING
        return self._sample(t_wall_s, cycle)

    def _sample(self, t_wall_s: float, cycle: _Cycle) -> DeviceInput:
        assert cycle.tpdo1 is not None and cycle.tpdo2 is not None
        pair = (cycle.tpdo1, cycle.tpdo2)
        self._repeats = self._repeats + 1 if pair == self._last_pair else 0
        self._last_pair = pair
        if self._repeats >= self.stale_cycles - 1:
            self.counts.stale += 1
            return _LOST
        if not self._link_alive(t_wall_s):
            return _NOTHING
        t1 = self.link.tpdo1.unpack(cycle.tpdo1)
        t2 = self.link.tpdo2.unpack(cycle.tpdo2)
        status = t1[self._i_status]
        self.state = co.state_of(status)
        restarted = self._restart
        last = self._last_sample_sync
        periods = 0 if last is None else cycle.sync - last
        lost = last is not None and cycle.sync - last > 1
        self._last_sample_sync = cycle.sync
        self._restart = False
        sample = AxisSample(
            self.link.position.si(t1[self._i_pos]), self.link.p1.si(t2[self._i_p1]),
            self.link.p2.si(t2[self._i_p2]), self.state is co.DeviceState.ACTIVE,
            periods, restarted, co.spool_fraction(t1[self._i_spool], self.link.spool_full_scale),
            bool(status & co.BIT_REFERENCE_MARK))
        # after a missed cycle the pair may answer the missed SYNC (docs/cia408.md,
        # "Freshness"): its time is uncertain by a cycle
        return DeviceInput(sample, lost, timing_uncertain=lost)

    def _link_alive(self, t_wall_s: float) -> bool:
        hb = self.heartbeat
        if hb.state is not None and hb.state != co.HB_OPERATIONAL:
            return False
        return hb.last_s is None or t_wall_s - hb.last_s <= self.heartbeat_timeout_s

    def _on_heartbeat(self, t_wall_s: float, data: bytes) -> DeviceInput:
        if len(data) != 1:
            self.counts.wrong_length += 1
            return _NOTHING
        state = data[0] & 0x7F
        hb = self.heartbeat
        if state == co.HB_BOOTUP:
            hb.boot_ups += 1
            log.error("valve %d booted again (boot-up message): it needs the boot sequence",
                      self.link.node_id)
        if state != hb.state:
            hb.history.append(state)
            if hb.state is not None:
                log.warning("valve %d: NMT state 0x%02X -> 0x%02X", self.link.node_id,
                            hb.state, state)
        hb.last_s, hb.state = t_wall_s, state
        return _NOTHING

    def _on_emcy(self, t_wall_s: float, data: bytes) -> DeviceInput:
        if len(data) != 8:
            self.counts.wrong_length += 1
            return _NOTHING
        code, register, vendor = _EMCY.unpack(data)
        self.emergencies.append(Emergency(t_wall_s, code, register, vendor))
        if code == co.EMCY_NO_ERROR:
            log.warning("valve %d: EMCY 0x0000 (its faults are gone)", self.link.node_id)
        else:
            log.error("valve %d: EMCY 0x%04X, error register 0x%02X", self.link.node_id, code,
                      register)
        return _NOTHING

    # --- the master side of the device state machine -------------------------------------
    def request_fault_reset(self) -> None:
        """The operator's request: the next commands carry a rising edge of the R bit."""
        self._reset_requested = True

    def _control_word(self, want: co.Request) -> int:
        st = self.state
        if st in co.FAULT_STATES:
            if self._reset_requested and not self._reset_sent:
                self._reset_sent = True
                return co.control_word(co.Request.DISABLED, reset=True)
            return co.control_word(co.Request.HOLD)
        if self._reset_sent:  # the fault is gone: the R bit falls again
            self._reset_requested = self._reset_sent = False
        if want is co.Request.ACTIVE and st is not co.DeviceState.ACTIVE:
            # one step per cycle, each after the status word showed the previous one
            if st is co.DeviceState.HOLD:
                return co.control_word(co.Request.ACTIVE)
            if st is co.DeviceState.DISABLED:
                return co.control_word(co.Request.HOLD)
            return co.control_word(co.Request.DISABLED)
        return co.control_word(want)

    def _rpdo(self, cw: int, setpoint: float) -> Frame:
        values = [0, 0]
        values[self._rpdo_order[0]] = cw
        values[self._rpdo_order[1]] = co.spool_raw(setpoint, self.link.spool_full_scale)
        return self._rpdo_id, self.link.rpdo.pack(*values)

    def command(self, setpoint: float) -> Frame:
        return self._rpdo(self._control_word(co.Request.ACTIVE), setpoint)

    def hold(self) -> Frame:
        return self._rpdo(self._control_word(co.Request.HOLD), 0.0)

    def disable(self) -> Frame:
        """For the shutdown: DISABLED (after a HOLD)."""
        return self._rpdo(co.control_word(co.Request.DISABLED), 0.0)

    def restart(self) -> None:
        self._restart = True
        self._last_sample_sync = None
        self._last_pair = None
        self._repeats = 0
