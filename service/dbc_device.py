"""The project's own DBC profile of the axis (``dbc/ehfdi.dbc``): SENSOR_DATA in, VALVE_CMD
out, the node's NODE_STATUS heartbeat; the first implementation of the device port
(``service/device.py``).

Cycle count. The node sends one SENSOR_DATA frame per period, so the samples' periods come
from the 4-bit alive counters, not from the arrival times: the first frame is period 0,
each valid frame advances by the counter delta (mod 16, 1 when none was lost, at most
``max_counter_delta``).

A counter that jumps further ahead (``max_counter_delta`` < delta < 8: a WRONG_SEQUENCE
frame, rejected; the receiver takes its counter as the new reference) is a
resynchronisation: the counter no longer counts periods, so its raw delta is never added.
The next accepted frame advances by

* for a real-time node (NODE_STATUS Lockstep = 0): the gap since the last sample measured
  by the runtime's clock, in the counter's phase (the count congruent to the counter
  difference mod 16 nearest to the clock's count), so the trajectory stays aligned with
  the axis;
* for a lockstep node (or before any NODE_STATUS): one period for every rejected frame
  plus its own delta from the new reference (a lockstep node sends one frame per period,
  so each frame is at least one period): at most ``max_counter_delta`` per frame.

After a reception timeout (:meth:`DbcDevice.restart`) the counter check restarts and the
first frame after it advances by the same rule (one period for a lockstep node).

The machine's controller's MACHINE_STATUS (the permission for an active test) comes in on
the same bus and through the same receiver (its rejections are counted with the rest):
``service/machine_permit.py``.
"""

import logging

from dbc.codec import Codec
from dbc.e2e import BEHIND, CounterTx, E2EStatus
from dbc.frame import ReceivedFrame
from dbc.messages import (
    ControlWord,
    NodeState,
    NodeStatus,
    RejectCounts,
    Rejected,
    SensorData,
    SupplyData,
    ValveCommand,
)
from dbc.receiver import Receiver
from service.config import RuntimeConfig
from service.device import AxisSample, DeviceInput, Frame
from service.machine_permit import MESSAGE as MACHINE_STATUS
from service.machine_permit import PermitReception

log = logging.getLogger(__name__)

# members bound once (an Enum attribute lookup costs ~0.1 us; these are per frame)
_INITIAL, _SOME_LOST, _WRONG = E2EStatus.INITIAL, E2EStatus.OK_SOME_LOST, E2EStatus.WRONG_SEQUENCE
_ACTIVE, _HOLD = ControlWord.ACTIVE, ControlWord.HOLD
_NODE_ACTIVE = NodeState.ACTIVE
_NOTHING = DeviceInput(None)
_LOST = DeviceInput(None, True)


class DbcDevice:
    """The valve node of the DBC profile, as the service's device port."""

    def __init__(self, codec: Codec, runtime: RuntimeConfig) -> None:
        self.codec = codec
        self.period_s = runtime.period_s
        # the other messages of the contract (fault injection, our own frames) are not for
        # the service: skipped without counting (Receiver.is_foreign)
        # SUPPLY_DATA is optional (a log recorded before it existed has a DBC without it)
        # so is MACHINE_STATUS (the machine's permission for an active test)
        optional = {name for name in ("SUPPLY_DATA", MACHINE_STATUS) if codec.has_message(name)}
        self.receiver = Receiver(codec, {"SENSOR_DATA", "NODE_STATUS"} | optional,
                                 runtime.max_counter_delta)
        self.permit = (PermitReception(self.receiver, codec, runtime.test_permit_timeout_s)
                       if MACHINE_STATUS in optional else None)
        self._permit_id = self.permit.frame_id if self.permit is not None else -1
        self._sensor_id = codec.frame_id("SENSOR_DATA")
        self.node_status: NodeStatus | None = None
        """The node's last heartbeat (it tells whether the node runs in lockstep)."""
        self._tx_command = CounterTx()
        self._started = False
        self._resync_frames = 0  # frames rejected as counter jumps since the last sample
        self._echo_counter = 0  # counter of the last sample (echoed by the commands)
        self._last_sample_s: float | None = None  # wall time of the last sample

    @property
    def rejected(self) -> RejectCounts:
        return self.receiver.counts

    def frame_ids(self) -> frozenset[int]:
        return self.codec.frame_ids()

    def shared_ids(self) -> frozenset[int]:
        return frozenset()

    def receive(self, frame: ReceivedFrame) -> DeviceInput | None:
        t_wall_s, arbitration_id, data, is_extended, is_remote, is_error = frame
        if arbitration_id == self._permit_id and not (is_extended or is_error):
            return self.permit.receive(frame)  # type: ignore[union-attr]
        receiver = self.receiver
        if receiver.is_foreign(arbitration_id, is_extended=is_extended, is_error=is_error):
            return None
        got = receiver.receive_checked(arbitration_id, data, is_extended=is_extended,
                                       is_remote=is_remote, is_error=is_error)
        msg = got.result
        if msg.__class__ is SensorData:
            return self._sample(t_wall_s, msg, got.e2e_status, got.counter_delta)
        if msg.__class__ is SupplyData:
            return DeviceInput(None, False, msg.supply_pressure_pa)
        if msg.__class__ is Rejected:
            log.debug("service rejected frame 0x%X: %s", arbitration_id, msg.detail)
            if got.e2e_status is not _WRONG or arbitration_id != self._sensor_id:
                return _NOTHING
            if got.counter_delta is None or got.counter_delta < BEHIND:
                # a jump ahead: the receiver took this frame's counter as its reference,
                # the next sample's periods come from a resynchronisation
                self._resync_frames += 1
            # else an old frame (delayed, reordered, replayed): ignored, reference kept
            return _LOST
        if msg.__class__ is NodeStatus:
            self.node_status = msg
        return _NOTHING

    def _sample(self, t_wall_s: float, msg: SensorData, status: E2EStatus | None,
                delta: int | None) -> DeviceInput:
        restarted = not self._started or status is _INITIAL or delta is None
        if not self._started:  # the very first frame: period 0
            periods = 0
            self._started = True
        elif restarted:  # the first frame after a timeout: the gap
            periods = self._gap_periods(t_wall_s, msg.counter, 1)
        elif self._resync_frames:
            periods = self._gap_periods(t_wall_s, msg.counter, self._resync_frames + delta)  # type: ignore[operator]
        else:
            periods = delta  # type: ignore[assignment]
        self._resync_frames = 0
        self._echo_counter = msg.counter
        self._last_sample_s = t_wall_s
        sample = AxisSample(msg.position_m, msg.p1_pa, msg.p2_pa, msg.node_state is _NODE_ACTIVE,
                            periods, restarted, None, msg.reference_mark)
        return DeviceInput(sample, status is _SOME_LOST)

    def _gap_periods(self, t_wall_s: float, counter: int, lockstep_periods: int) -> int:
        """Periods since the last sample when the counter cannot count them (after a
        timeout or a counter jump): for a node in real time the clock gives the gap and the
        counter its phase (the count n = delta (mod 16) nearest to the clock's), so the
        service's time and trajectory stay aligned with the node's. A node in lockstep
        (NODE_STATUS.Lockstep, or no heartbeat seen yet) has no clock to follow:
        ``lockstep_periods`` (one per frame received)."""
        st = self.node_status
        if self._last_sample_s is None or st is None or st.lockstep:
            return lockstep_periods
        est = (t_wall_s - self._last_sample_s) / self.period_s
        delta = (counter - self._echo_counter) & 0x0F  # from the last sample
        return max(1, delta + 16 * round((est - delta) / 16))

    def command(self, setpoint: float) -> Frame:
        return self.codec.encode(ValveCommand(self._tx_command.next(), self._echo_counter,
                                              _ACTIVE, setpoint))

    def hold(self) -> Frame:
        return self.codec.encode(ValveCommand(self._tx_command.next(), self._echo_counter,
                                              _HOLD, 0.0))

    def restart(self) -> None:
        self.receiver.reset("SENSOR_DATA")
        self._resync_frames = 0

    def tick(self, t_wall_s: float) -> list[Frame]:
        return []

    def peer_in_real_time(self) -> bool:
        st = self.node_status
        return st is not None and not st.lockstep
