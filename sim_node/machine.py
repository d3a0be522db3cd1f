"""The machine's controller as the sim node stands in for it: its MACHINE_STATUS frame, the
permission for the service's active standstill tests (``dbc/ehfdi.dbc``; the service side
is ``service/machine_permit.py``). On a real machine a PLC sends it, on either profile's
bus; here whoever runs the simulated axis sends it beside the axis's own frames: the DBC
node in each period (``sim_node/node.py``), the CiA 408 valve's runtime in each plant
period (``sim_node/cia408_runtime.py``).

``permit`` may be changed while it runs (granted or withdrawn from the next frame on)."""

from dbc.codec import Codec
from dbc.e2e import CounterTx
from dbc.messages import MachineStatus
from sim_node.config import MachineConfig

Frame = tuple[int, bytes]


class MachineStandIn:
    """MACHINE_STATUS of one axis every ``cfg.period_s`` of the simulator's time (none when
    it is 0), TestPermit from :attr:`permit`; E2E protected with ``codec`` (the axis's ids)."""

    def __init__(self, codec: Codec, cfg: MachineConfig) -> None:
        self.codec = codec
        self.period_s = cfg.period_s
        self.permit = cfg.test_permit
        self._tx = CounterTx()
        self._next_s = 0.0
        self.sent = 0

    def frames(self, t_s: float) -> list[Frame]:
        """The frame due at simulated time ``t_s`` (none when not due)."""
        if self.period_s <= 0.0 or t_s + 1e-9 < self._next_s:
            return []
        self._next_s += self.period_s
        if self._next_s <= t_s:  # (a jump in time: the next one a period from now)
            self._next_s = t_s + self.period_s
        self.sent += 1
        return [self.codec.encode(MachineStatus(self._tx.next(), self.permit))]
