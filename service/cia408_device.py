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

The machine's permission for an active test is not the valve's: the machine's controller
sends its MACHINE_STATUS on the same bus (the DBC frame, at the service node's RPDO1 id),
received here beside the PDOs (``service/machine_permit.py``; docs/cia408.md, "The
machine's permission").
"""

import logging
import struct
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from dbc import cia408 as co
from dbc.codec import Codec
from dbc.frame import ReceivedFrame
from dbc.messages import RejectCounts
from service.device import AxisSample, DeviceInput, Frame
from service.machine_permit import PermitReception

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


@dataclass(frozen=True, slots=True)
class PdoMap:
    """Where the valve's frames and the objects in them are (from the link): the COB-IDs
    of its node id and each object's position in its PDO."""

    tpdo1_id: int
    tpdo2_id: int
    tpdo3_id: int
    """-1: the valve reports no supply pressure."""
    emcy_id: int
    heartbeat_id: int
    rpdo_id: int
    ids: frozenset[int]
    i_status: int
    i_spool: int
    i_pos: int
    i_p1: int
    i_p2: int
    rpdo_order: tuple[int, int]
    """The positions of the control word and the spool setpoint in the RPDO."""

    @classmethod
    def of(cls, link: ValveLink) -> "PdoMap":
        nid = link.node_id
        tpdo1, tpdo2 = co.TPDO1_BASE + nid, co.TPDO2_BASE + nid
        tpdo3 = co.TPDO3_BASE + nid if link.supply is not None else -1
        emcy, heartbeat = co.EMCY_BASE + nid, co.HEARTBEAT_BASE + nid
        t1, t2, r = link.tpdo1.entries, link.tpdo2.entries, link.rpdo.entries
        return cls(tpdo1, tpdo2, tpdo3, emcy, heartbeat, co.RPDO1_BASE + nid,
                   frozenset({tpdo1, tpdo2, tpdo3, emcy, heartbeat}),
                   t1.index((co.STATUS_WORD, 0)), t1.index((co.SPOOL_ACTUAL, 1)),
                   t1.index((co.POSITION_ACTUAL, 1)), t2.index((co.P1_ACTUAL, 1)),
                   t2.index((co.P2_ACTUAL, 1)),
                   (r.index((co.CONTROL_WORD, 0)), r.index((co.SPOOL_SETPOINT, 1))))


@dataclass(slots=True)
class _SyncCount:
    """The SYNCs counted (the service's time base) and the cycle under way."""

    syncs: int = 0
    counter: int = 0
    """The last SYNC's counter (0x1019)."""
    cycle: _Cycle | None = None
    next_s: float | None = None
    """When this side sends the next SYNC (``sync_produced_here``)."""


@dataclass(slots=True)
class _Freshness:
    """What tells a fresh sample: the SYNC of the last one, the restart of the count, the
    last TPDO pair and how often it repeated."""

    last_sample_sync: int | None = None
    restart: bool = True
    last_pair: tuple[bytes, bytes] | None = None
    repeats: int = 0


@dataclass(slots=True)
class _MasterHeartbeat:
    frame: Frame
    period_s: float
    """0: another axis sends it."""
    next_s: float | None = None


@dataclass(slots=True)
class _FaultReset:
    """The operator's fault reset: asked for, and its rising edge of R sent."""

    requested: bool = False
    sent: bool = False


class CiA408Device:
    """The CiA 408 valve as the service's device port."""

    def __init__(self, link: ValveLink, *, cycle_s: float = 0.001,
                 heartbeat_timeout_s: float = 0.25, stale_cycles: int = 3,
                 master_node_id: int = 0x7F, master_heartbeat_s: float = 0.1,
                 sync_produced_here: bool = True, heartbeat_produced_here: bool = True,
                 codec: Codec | None = None, test_permit_timeout_s: float = 0.05,
                 max_counter_delta: int = 3) -> None:
        """``codec``: the service's DBC codec of the axis, whose MACHINE_STATUS (the
        machine's permission for an active test) the port receives too (None: none; the
        timeout restarts its counter check, ``max_counter_delta`` its jumps).
        ``sync_produced_here``: :meth:`tick` sends the SYNC (lockstep, tests); False:
        another producer sends it (the runtime's ``send_periodic`` task, the kernel's
        broadcast manager on SocketCAN, or the machine's PLC) and the cycles start at the
        SYNC frames received. ``heartbeat_produced_here``: :meth:`tick` sends the master's
        heartbeat (False: another axis of the same service on this bus sends it; a master
        has one heartbeat, whatever the number of valves)."""
        self.link = link
        self.sync_produced_here = sync_produced_here
        self.heartbeat_produced_here = heartbeat_produced_here
        self.cycle_s = cycle_s  # the service's sample period (config: runtime.period_s)
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.stale_cycles = stale_cycles
        self._map = PdoMap.of(link)
        self._sync = _SyncCount()
        self._fresh = _Freshness()
        self._master = _MasterHeartbeat(
            (co.HEARTBEAT_BASE + master_node_id, bytes([co.HB_OPERATIONAL])),
            master_heartbeat_s if heartbeat_produced_here else 0.0)
        self._reset = _FaultReset()
        self.counts = _Counts()
        self.heartbeat = _Heartbeat()
        self.emergencies: list[Emergency] = []
        self.state: co.DeviceState | None = None
        """The valve's device state from its last status word."""
        self.permit = PermitReception.of(codec, test_permit_timeout_s, max_counter_delta)
        self._permit_id = self.permit.frame_id if self.permit is not None else -1

    @classmethod
    def from_config(cls, link: ValveLink, cfg: "ServiceConfig", *,
                    sync_produced_here: bool, heartbeat_produced_here: bool = True,
                    codec: Codec | None = None) -> "CiA408Device":
        """``codec``: the service's codec of the axis (its MACHINE_STATUS is received)."""
        dev, rt = cfg.device, cfg.runtime
        return cls(link, cycle_s=cfg.device.cycle_s,
                   heartbeat_timeout_s=dev.heartbeat_timeout_s,
                   master_node_id=dev.master_node_id,
                   master_heartbeat_s=dev.master_heartbeat_ms / 1e3,
                   sync_produced_here=sync_produced_here,
                   heartbeat_produced_here=heartbeat_produced_here, codec=codec,
                   test_permit_timeout_s=rt.test_permit_timeout_s,
                   max_counter_delta=rt.max_counter_delta)

    # --- port ---------------------------------------------------------------------
    @property
    def rejected(self) -> RejectCounts:
        own = self.counts.as_reject_counts()
        return own if self.permit is None else own + self.permit.rejected

    def frame_ids(self) -> frozenset[int]:
        """The valve's TPDOs, EMCY and heartbeat (what it sends; its node id's COB-IDs), and
        the machine's MACHINE_STATUS for this axis."""
        return frozenset(i for i in (*self._map.ids, self._permit_id) if i >= 0)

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
                self._sync.next_s is None or t_wall_s + 1e-9 >= self._sync.next_s):
            frames.append(self.sync_frame())
            nxt = (t_wall_s if self._sync.next_s is None else self._sync.next_s) + self.cycle_s
            self._sync.next_s = nxt if nxt > t_wall_s else t_wall_s + self.cycle_s
        if self._master.period_s > 0.0 and (
                self._master.next_s is None or t_wall_s + 1e-9 >= self._master.next_s):
            frames.append(self._master.frame)
            self._master.next_s = t_wall_s + self._master.period_s
        return frames

    def sync_frame(self) -> Frame:
        """The SYNC starting the next cycle (with its counter when 0x1019 asks for one)."""
        overflow = self.link.sync_counter_overflow
        counter = self._sync.counter % overflow + 1 if overflow else None
        self._start_cycle(counter)
        return co.SYNC_COB_ID, b"" if counter is None else bytes([counter])

    def _start_cycle(self, counter: int | None) -> None:
        """A SYNC: the cycle it starts is ``counter - last counter`` (mod the overflow)
        SYNCs after the last one, so a SYNC this side missed still counts its period;
        without a counter, one."""
        count = self._sync
        cycle = count.cycle
        if cycle is not None and (cycle.tpdo1 is None or cycle.tpdo2 is None):
            self.counts.missed_cycles += 1
        overflow = self.link.sync_counter_overflow
        step = 1
        if counter is not None and overflow and cycle is not None:
            step = (counter - count.counter) % overflow or overflow
        if counter is not None:
            count.counter = counter
        count.syncs += step
        if cycle is None:
            count.cycle = _Cycle(count.syncs)
        else:  # one record for every cycle: no allocation per SYNC
            cycle.sync, cycle.tpdo1, cycle.tpdo2 = count.syncs, None, None

    def receive(self, frame: ReceivedFrame) -> DeviceInput | None:
        t_wall_s, arbitration_id, data, is_extended, is_remote, is_error = frame
        if is_extended or is_error:
            return None
        if arbitration_id == self._permit_id:
            return self.permit.receive(frame)  # type: ignore[union-attr]
        if is_remote:
            return None
        if arbitration_id == co.SYNC_COB_ID:
            if not self.sync_produced_here:
                self._start_cycle(data[0] if len(data) == 1 else None)
            return None
        ids = self._map
        if arbitration_id not in ids.ids:
            return None
        if arbitration_id == ids.heartbeat_id:
            return self._on_heartbeat(t_wall_s, data)
        if arbitration_id == ids.emcy_id:
            return self._on_emcy(t_wall_s, data)
        if arbitration_id == ids.tpdo3_id:
            if len(data) != 4 or self.link.supply is None:
                self.counts.wrong_length += 1
                return _NOTHING
            return DeviceInput(None, False,
                               self.link.supply.si(int.from_bytes(data, "little", signed=True)))
        cycle = self._sync.cycle
        if cycle is None:  # before the first SYNC
            self.counts.late += 1
            return _NOTHING
        if arbitration_id == ids.tpdo1_id:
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
        fresh, where, link = self._fresh, self._map, self.link
        fresh.repeats = fresh.repeats + 1 if pair == fresh.last_pair else 0
        fresh.last_pair = pair
        if fresh.repeats >= self.stale_cycles - 1:
            self.counts.stale += 1
            return _LOST
        if not self._link_alive(t_wall_s):
            return _NOTHING
        t1 = link.tpdo1.unpack(cycle.tpdo1)
        t2 = link.tpdo2.unpack(cycle.tpdo2)
        status = t1[where.i_status]
        self.state = co.state_of(status)
        restarted = fresh.restart
        last = fresh.last_sample_sync
        periods = 0 if last is None else cycle.sync - last
        lost = last is not None and cycle.sync - last > 1
        fresh.last_sample_sync = cycle.sync
        fresh.restart = False
        sample = AxisSample(
            link.position.si(t1[where.i_pos]), link.p1.si(t2[where.i_p1]),
            link.p2.si(t2[where.i_p2]), self.state is co.DeviceState.ACTIVE,
            periods, restarted, co.spool_fraction(t1[where.i_spool], link.spool_full_scale),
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
        self._reset.requested = True

    def _control_word(self, want: co.Request) -> int:
        st = self.state
        if st in co.FAULT_STATES:
            if self._reset.requested and not self._reset.sent:
                self._reset.sent = True
                return co.control_word(co.Request.DISABLED, reset=True)
            return co.control_word(co.Request.HOLD)
        if self._reset.sent:  # the fault is gone: the R bit falls again
            self._reset.requested = self._reset.sent = False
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
        values[self._map.rpdo_order[0]] = cw
        values[self._map.rpdo_order[1]] = co.spool_raw(setpoint, self.link.spool_full_scale)
        return self._map.rpdo_id, self.link.rpdo.pack(*values)

    def command(self, setpoint: float) -> Frame:
        return self._rpdo(self._control_word(co.Request.ACTIVE), setpoint)

    def hold(self) -> Frame:
        return self._rpdo(self._control_word(co.Request.HOLD), 0.0)

    def disable(self) -> Frame:
        """For the shutdown: DISABLED (after a HOLD)."""
        return self._rpdo(co.control_word(co.Request.DISABLED), 0.0)

    def restart(self) -> None:
        self._fresh.restart = True
        self._fresh.last_sample_sync = None
        self._fresh.last_pair = None
        self._fresh.repeats = 0
