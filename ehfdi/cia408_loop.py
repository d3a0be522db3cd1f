"""A scenario on the CiA 408 profile in one loop, frame by frame: the simulated CiA 408
valve (``sim_node/cia408_valve.py``) and the service with its CiA 408 device port, booted
by the real boot sequence over an in-process link, then cycled by the service's SYNC.
No python-can, no threads: the clock is the simulator's time, so a run is repeatable.

Per plant period k, as on a bus in real time:

1. the service ticks (its SYNC when a cycle begins, its heartbeat, supervision);
2. the valve takes the SYNC (applying the RPDO of the previous cycle) and answers with its
   TPDOs; the service answers those with the RPDO (applied at the next SYNC);
3. the valve ticks (heartbeat), the machine's controller sends its MACHINE_STATUS when
   due (the permission for active tests, ``sim_node/machine.py``), and the valve
   integrates the period with the spool demand in force.

``valve_hook(k, valve)`` runs before each period: tests inject the device's own faults
through it (``valve.faults``), or drop frames.
"""

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dbc.frame import ReceivedFrame
from ehfdi.frame_loop import Periods, run_periods, tracking_rms
from ehfdi.scenario import Scenario
from ehfdi.wiring import build_axis
from service.cia408_boot import LinkedNetwork, boot_valve
from service.cia408_device import CiA408Device
from service.config import ServiceConfig, at_cycle
from service.device import Frame
from service.driver import ServiceDriver
from service.events import ServiceEvent
from service.node import ServiceNode
from service.pipeline import Pipeline
from sim_node.cia408_valve import CiA408Valve

Drop = Callable[[int, Frame], bool]
"""Whether frame ``(id, data)`` sent in period k is lost (True) on its way."""


def _never(_k: int, _frame: Frame) -> bool:
    return False


@dataclass(slots=True)
class Cia408Result:
    t_s: np.ndarray
    error_m: np.ndarray
    command: np.ndarray
    valve: CiA408Valve
    service: ServiceNode
    device: CiA408Device
    boot_frames: list[tuple[str, Frame]]
    """The boot sequence as it crossed the link, in order: (sender, (id, data)), the
    sender "peer" (the valve) or "master" (the service)."""
    service_states: list[str]
    comm_faults: list[str]
    events: list[tuple[float, ServiceEvent]] = field(default_factory=list)

    def rms(self, t_from_s: float, t_to_s: float | None = None) -> float:
        return tracking_rms(self.t_s, self.error_m, t_from_s, t_to_s)


def run_cia408_loop(scenario: Scenario, *, service: ServiceConfig | None = None,
                    node_id: int = 1, cycle_periods: int = 1,
                    valve_hook: Callable[[int, CiA408Valve], None] | None = None,
                    drop: Drop = _never) -> Cia408Result:
    axis = build_axis(scenario, service=service)
    base = axis.service_cfg
    cfg = at_cycle(dataclasses.replace(base, device=dataclasses.replace(
        base.device, node_id=node_id)), cycle_periods * base.runtime.period_s)
    valve = CiA408Valve(axis.sim, node_id, reference_mark_m=axis.node_cfg.reference_mark_m)
    power_on = [("peer", f) for f in valve.boot()]
    net = LinkedNetwork(lambda cid, data: valve.handle(0.0, cid, data))
    link = boot_valve(net, cfg.device)
    boot_log = power_on + net.log
    device = CiA408Device.from_config(link, cfg, sync_produced_here=True, codec=axis.codec)
    svc = ServiceNode(Pipeline(cfg), cfg, axis.codec, device)
    machine = axis.machine()
    out: list[Frame] = []
    driver = ServiceDriver(svc, out.append)
    run = Periods.of(axis)

    def to_valve(k: int, t_s: float, frames: list[Frame]) -> list[Frame]:
        answers: list[Frame] = []
        for f in frames:
            if not drop(k, f):
                answers += valve.handle(t_s, *f)
        return answers

    def to_service(k: int, t_s: float, frames: list[Frame]) -> None:
        for f in frames:
            if drop(k, f):
                continue
            driver.receive(ReceivedFrame(t_s, f[0], f[1]))
            run.note(svc)

    def period(k: int, t_s: float) -> float:
        driver.tick(t_s)
        run.note(svc)
        ticked, out[:] = list(out), []
        replies = to_valve(k, t_s, ticked)
        to_service(k, t_s, replies + valve.tick(t_s) + machine.frames(t_s))
        commands, out[:] = list(out), []
        to_service(k, t_s, to_valve(k, t_s, commands))
        return valve.end_period()

    run_periods(axis, svc, run, period,
                None if valve_hook is None else lambda k: valve_hook(k, valve))
    return Cia408Result(run.t_s, run.error_m, run.command, valve, svc, device, boot_log,
                        run.service_states, run.comm_faults, run.events)


__all__ = ["Cia408Result", "run_cia408_loop"]
