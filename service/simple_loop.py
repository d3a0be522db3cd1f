"""A plain proportional position loop with velocity feed-forward, speaking the CAN contract.

Stand-in controller for the demo until the supervisory service (ARC) exists:
u = kp (x_d - x) + k_ff v_d, saturated to [-1, 1]. Time is the count of sensor frames
received times the period (the node sends one per period).
"""

from dataclasses import dataclass

from dbc.codec import Codec, ControlWord, Receiver, SensorData, ValveCommand
from dbc.e2e import CounterTx
from service.config_io import bounded
from service.trajectory import Trajectory

Frame = tuple[int, bytes]


@dataclass(frozen=True, slots=True)
class ProportionalLoopConfig:
    kp_per_m: float = bounded(40.0, gt=0.0)
    velocity_ff_s_per_m: float = bounded(2.9, ge=0.0)  # ~ A1 / (k_q sqrt(Ps/2))
    period_s: float = bounded(0.001, gt=0.0)


class ProportionalLoop:
    def __init__(self, cfg: ProportionalLoopConfig, trajectory: Trajectory, codec: Codec) -> None:
        self.cfg = cfg
        self.trajectory = trajectory
        self.codec = codec
        self.receiver = Receiver(codec, {"SENSOR_DATA"})
        self._tx = CounterTx()
        self.samples = 0

    def handle(self, arbitration_id: int, data: bytes) -> Frame | None:
        """A command frame in reply to a valid sensor frame, else None."""
        if arbitration_id != self.codec.frame_id("SENSOR_DATA"):
            return None
        msg = self.receiver.receive(arbitration_id, data)
        if not isinstance(msg, SensorData):
            return None
        t = self.samples * self.cfg.period_s
        self.samples += 1
        ref = self.trajectory.sample(t)
        u = self.cfg.kp_per_m * (ref.position_m - msg.position_m)
        u += self.cfg.velocity_ff_s_per_m * ref.velocity_m_per_s
        u = min(max(u, -1.0), 1.0)
        return self.codec.encode(
            ValveCommand(self._tx.next(), msg.counter, ControlWord.ACTIVE, u)
        )
