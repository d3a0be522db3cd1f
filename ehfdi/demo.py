"""The main job: a scenario end to end, the simulated axes and the supervisory service in
one process on python-can's virtual bus (``ehfdi demo``), N axes or one.

One loop (:func:`run_axes`) for every profile: the profile's simulated nodes
(``DeviceProfile.demo_side``: the DBC sim node's runtime, or the CiA 408 valves booted by
the service and cycled by its SYNC) and the service (:class:`ServiceRuntime`, the
configured ARC or PID controller, one driver per axis) on virtual bus handles of one
channel, interleaved in one thread. Figures come from the simulator's truth.

In lockstep the service's clock is the simulator's time (its sensor timeout is in simulated
time, like the node's watchdog), so a run is deterministic whatever the machine's load; in
real-time mode both use the wall clock.
"""

import dataclasses
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from dbc.bus import BusConfig, open_bus
from dbc.config_io import ConfigError
from ehfdi.axes import check_axes
from ehfdi.cli.progress import Progress
from ehfdi.profiles import DemoSide, DeviceProfile, NodeFigures, get_profile
from ehfdi.profiles.cia408 import CiA408Profile
from ehfdi.scenario import Scenario
from ehfdi.wiring import Axis, build_axis
from service.config import ServiceConfig, load_service_config
from service.node import ServiceNode
from service.pipeline import Pipeline
from service.runtime import ServiceRuntime
from sim_node.simulator import Simulator

if TYPE_CHECKING:
    from service.recording.live import LiveAddress
    from service.recording.recorder import McapRecorder

SETTLE_S = 2.0


@dataclass(frozen=True, slots=True)
class TrackingFigures:
    """The simulator's truth over the run: tracking error after the settling time (and
    before and after the first fault's onset) and the chamber pressures' ranges."""

    tracking_rms_m: float
    tracking_rms_before_fault_m: float
    tracking_rms_after_fault_m: float | None
    tracking_max_m: float
    tracking_final_m: float
    p1_range_pa: tuple[float, float]
    p2_range_pa: tuple[float, float]


@dataclass(frozen=True, slots=True)
class RunCounts:
    """How the run went: its speed, the node's and the service's counts, the recorder's
    losses."""

    wall_s: float
    realtime_factor: float
    lockstep_timeouts: int
    overruns: int
    watchdog_trips: int
    rejected_frames: int
    service_samples: int
    service_timeouts: int
    service_rejected_frames: int
    nan_commands: int
    recorder_dropped: int = 0


@dataclass(frozen=True, slots=True)
class DemoSummary:
    """One demo run: what ran, its tracking, its counts and the service's fault story."""

    scenario: str
    controller: str
    mode: str
    duration_s: float
    fault_onset_s: float | None
    tracking: TrackingFigures
    counts: RunCounts
    faults: tuple[dict[str, object], ...] = ()
    fault_status_changes: tuple[dict[str, object], ...] = ()
    mcap: str | None = None
    profile: str = "dbc"

    def as_json(self) -> dict[str, object]:
        """The summary as one flat JSON object (``ehfdi demo --json``)."""
        out = {f: getattr(self, f) for f in ("scenario", "controller", "mode", "duration_s",
                                              "fault_onset_s")}
        return {**out, **asdict(self.tracking), **asdict(self.counts), "faults": self.faults,
                "fault_status_changes": self.fault_status_changes, "mcap": self.mcap,
                "profile": self.profile}


def _fault_changes(svc: ServiceNode) -> tuple[dict[str, object], ...]:
    """Every change of the service's fault status, oldest first."""
    return tuple({"t_s": round(c.t_s, 6), "events": list(c.events), "alarm": c.alarm,
                  "detected_class": c.detected_class, "isolated_as": c.isolated,
                  "accommodation": c.accommodation, "size": c.size,
                  "test_state": c.test_state}
                 for c in svc.fault_history)


def _faults(scenario: Scenario, svc: ServiceNode) -> tuple[dict[str, object], ...]:
    """One entry per detection episode (detection .. cleared, or the end of the run), against
    the scenario's truth: the injected fault whose onset came last before the detection
    (``id`` None: a false alarm)."""
    episodes: list[dict[str, object]] = []
    cur: dict[str, object] | None = None
    for c in svc.fault_history:
        if "detection" in c.events:
            det = c.detection_time_s if c.detection_time_s is not None else c.t_s
            before = [f for f in scenario.faults if f.onset_s <= det]
            truth = max(before, key=lambda f: f.onset_s) if before else None
            name = None if truth is None else truth.id or (truth.kind.name if truth.kind else None)
            cur = {"id": name,
                   "onset_s": truth.onset_s if truth is not None else None,
                   "detected_s": det, "detected_class": c.detected_class,
                   "isolated_as": "NONE", "isolated_s": None, "size": c.size,
                   "safe_stop_s": None, "cleared_s": None}
            episodes.append(cur)
        if cur is None:
            continue
        if "isolation" in c.events:
            cur["isolated_as"], cur["isolated_s"] = c.isolated, c.t_s
        if "safe_stop" in c.events:
            cur["safe_stop_s"] = c.t_s
        if c.detected_class != "NONE":
            cur["detected_class"], cur["size"] = c.detected_class, c.size
        if "cleared" in c.events:
            cur["cleared_s"] = c.t_s
            cur = None
    return tuple(episodes)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def run_scenario(scenario: Scenario, *, realtime: bool = False, channel: str | None = None,
                 progress: bool = False, service: ServiceConfig | None = None,
                 controller: Literal["arc", "pid"] | None = None,
                 record: Path | None = None) -> DemoSummary:
    """Run ``scenario`` in-process over a virtual bus; figures from the simulator's truth:
    :func:`run_axes` with one axis.

    ``service``: the service config (default ``config/service.yaml``), its trajectory
    replaced by the scenario's; ``controller`` ("arc"/"pid") overrides its controller;
    ``record``: write the service's MCAP log there.
    """
    cfg = service if service is not None else load_service_config()
    if controller is not None:
        cfg = dataclasses.replace(cfg, controller=controller)
    return run_axes([scenario], [cfg], realtime=realtime, channel=channel, progress=progress,
                    records=[record])[0]


def run_scenario_cia408(scenario: Scenario, *, channel: str | None = None,
                        progress: bool = False, service: ServiceConfig | None = None,
                        controller: Literal["arc", "pid"] | None = None,
                        node_id: int = 1, record: Path | None = None,
                        cycle_s: float | None = None) -> DemoSummary:
    """``scenario`` on the CiA 408 profile, in lockstep over a virtual bus: the simulated
    valve ``node_id`` and the service booting it by SDO, then cycling it by the SYNC in
    simulated time (``cycle_s``, default the config's), one SYNC cycle per step: the
    one-valve case of :func:`run_axes`."""
    base = service if service is not None else load_service_config()
    if controller is not None:
        base = dataclasses.replace(base, controller=controller)
    cfg = CiA408Profile().at_cycle(  # (sets the profile)
        dataclasses.replace(base, device=dataclasses.replace(base.device, node_id=node_id)),
        cycle_s if cycle_s is not None else base.device.cycle_s)
    return run_axes([scenario], [cfg], channel=channel, progress=progress,
                    records=[record])[0]


def run_axes(scenarios: Sequence[Scenario], services: Sequence[ServiceConfig], *,
             realtime: bool = False, channel: str | None = None, progress: bool = False,
             record_dir: Path | None = None,
             records: Sequence[Path | None] | None = None,
             live: "LiveAddress | None" = None) -> list[DemoSummary]:
    """Several axes (``scenarios[i]`` simulated against ``services[i]``, whose
    ``device.node_id`` sets its CAN ids) on one virtual bus, as the ``ehfdi sim-node
    --axes`` and ``ehfdi service --axes`` processes run them: the profile's simulated nodes
    (``DeviceProfile.demo_side``) and one service runtime with all the service's axes. Every
    axis gets its own summary and MCAP log (``record_dir/axis<node id>.mcap``, or
    ``records[i]``, None: not recorded); the run lasts the first scenario's duration.
    ConfigError if the axes mix profiles, do not fit their bus (``ehfdi.axes.check_axes``)
    or the profile cannot run so. ``live``: the first axis's log also served live there
    (service/recording/live.py), recorded or not."""
    profile, bus_cfg, axes = _axes(scenarios, services, channel)
    side = profile.demo_side(axes, realtime=realtime)
    several = len(axes) > 1
    codecs = [profile.codec(a.service_cfg, one_of_several=several) for a in axes]
    truths = [_Truth(a.periods) for a in axes]
    if records is None:
        records = [record_dir / f"axis{a.service_cfg.device.node_id}.mcap"
                   if record_dir is not None else None for a in axes]
    clock = time.monotonic
    sim0 = axes[0].sim
    t0 = clock()
    with ExitStack() as stack:
        side.open(stack, bus_cfg)
        svc_bus = stack.enter_context(open_bus(bus_cfg))
        devices = side.start(svc_bus, codecs)
        svcs = [ServiceNode(Pipeline(a.service_cfg), a.service_cfg, codec, device)
                for a, codec, device in zip(axes, codecs, devices, strict=True)]
        recorders = [_recorder(rec, a, svc, profile, side.mode, live if k == 0 else None)
                     for k, (rec, a, svc) in enumerate(zip(records, axes, svcs, strict=True))]
        srt = ServiceRuntime(svc_bus, svcs[0], clock if realtime else (lambda: sim0.t_s),
                             recorder=recorders[0],
                             axes=list(zip(svcs[1:], recorders[1:], strict=True)))

        def take(k: int) -> None:
            for truth, a, svc in zip(truths, axes, svcs, strict=True):
                truth.take(k, a.sim, svc.pipeline)

        # real time is paced from here, once the recorders are up (a live or real-time
        # recorder waits for its writer's start-up: paced from t0 the loop would first
        # run flat out to catch up with it)
        _loop(side, srt, take, clock(), axes, progress)
    dropped = [r.close().dropped if r is not None else 0 for r in recorders]
    wall = clock() - t0
    return [_summary(a, truth, side.figures(i), svc, wall, rec, d, side.mode, profile.name)
            for i, (a, truth, svc, rec, d) in enumerate(zip(axes, truths, svcs, records,
                                                            dropped, strict=True))]


def _axes(scenarios: Sequence[Scenario], services: Sequence[ServiceConfig],
          channel: str | None) -> tuple[DeviceProfile, BusConfig, list[Axis]]:
    """The run's profile, its virtual bus and its axes (checked against the bus)."""
    if len(scenarios) != len(services) or not scenarios:
        raise ValueError("one scenario per service config, at least one")
    names = {c.device.profile for c in services}
    if len(names) > 1:
        raise ConfigError("axes", "device.profile", "one run drives one device profile, not "
                          + " and ".join(sorted(names)))
    profile = get_profile(services[0].device.profile)
    bus_cfg = BusConfig("virtual", channel or f"ehfdi-demo-{os.getpid()}-{id(services)}", 0)
    cfgs = profile.demo_configs(services, bus_cfg.channel)
    check_axes(cfgs, "axes")
    duration = scenarios[0].duration_s
    return profile, bus_cfg, [build_axis(dataclasses.replace(sc, duration_s=duration),
                                         service=cfg)
                              for sc, cfg in zip(scenarios, cfgs, strict=True)]


def _loop(side: DemoSide, srt: ServiceRuntime, take: Callable[[int], None], t0: float,
          axes: Sequence[Axis], progress: bool) -> None:
    """The run: the profile's cycles until the first axis's periods are done, then the
    service's shutdown frames and the devices' way out."""
    sim0, periods = axes[0].sim, axes[0].periods
    shown = Progress(sys.stderr) if progress else None

    def state() -> str:
        return f"  t = {sim0.t_s:6.2f} / {axes[0].scenario.duration_s:g} s, {len(axes)} axes"

    k = 0
    while k < periods:
        done = side.cycle(k, srt, take, t0)
        if shown is not None and (k == 0 or k // 2000 != (k + done) // 2000):
            shown.update(state())
        k += done
    srt.stop()
    side.wind_down(srt)
    if shown is not None:
        shown.close(state())


def _recorder(record: Path | None, axis: Axis, svc: ServiceNode, profile: DeviceProfile,
              mode: str, live: "LiveAddress | None") -> "McapRecorder | None":
    if record is None and live is None:
        return None
    from service.recording.session import open_recorder

    sc = axis.scenario
    rec = open_recorder(record, axis.service_cfg, svc.codec, extra={
        "scenario": sc.name, "seed": sc.seed, "mode": mode,
        "fault_onset_s": min((f.onset_s for f in sc.schedule()), default="none")},
        extension=profile.log_extension(axis.service_cfg, svc.device, svc.codec),
        lossless=mode == "lockstep", live=live)  # in lockstep the loop may wait for the writer
    if live is not None:
        from ehfdi.live_option import live_url

        print(f"live view: {live_url(live.host, rec.live_port)}", file=sys.stderr, flush=True)
    return rec


class _Truth:
    """The simulator's truth per period: tracking error and chamber pressures."""

    def __init__(self, n: int) -> None:
        self.error_m = np.empty(n)
        self.p1_pa = np.empty(n)
        self.p2_pa = np.empty(n)

    def take(self, k: int, sim: Simulator, pipeline: Pipeline) -> None:
        """The truth against the reference the service follows (the trajectory, paused
        while an active test holds the axis, or the held position)."""
        st = sim.state
        self.error_m[k] = st.position_m - pipeline.reference(sim.t_s).position_m
        self.p1_pa[k], self.p2_pa[k] = st.p1_pa, st.p2_pa


def _summary(axis: Axis, truth: _Truth, node: NodeFigures, svc: ServiceNode, wall: float,
             record: Path | None, dropped: int, mode: str, profile: str) -> DemoSummary:
    scenario, sim = axis.scenario, axis.sim
    err, n = truth.error_m, axis.periods
    final_err = sim.state.position_m - svc.pipeline.reference(sim.t_s).position_m
    onset = min((f.onset_s for f in scenario.schedule()), default=None)
    i0 = round(SETTLE_S / sim.period_s)
    i_f = round(onset / sim.period_s) if onset is not None else n
    return DemoSummary(
        scenario=scenario.name,
        controller=axis.service_cfg.controller,
        mode=mode,
        duration_s=scenario.duration_s,
        fault_onset_s=onset,
        tracking=TrackingFigures(
            tracking_rms_m=_rms(err[i0:]),
            tracking_rms_before_fault_m=_rms(err[i0:max(i_f, i0)]),
            tracking_rms_after_fault_m=_rms(err[i_f:]) if onset is not None else None,
            tracking_max_m=float(np.max(np.abs(err[i0:]))) if n > i0 else math.nan,
            tracking_final_m=abs(final_err),
            p1_range_pa=(float(truth.p1_pa.min()), float(truth.p1_pa.max())),
            p2_range_pa=(float(truth.p2_pa.min()), float(truth.p2_pa.max()))),
        counts=RunCounts(
            wall_s=wall,
            realtime_factor=scenario.duration_s / wall,
            lockstep_timeouts=node.lockstep_timeouts,
            overruns=node.overruns,
            watchdog_trips=node.watchdog_trips,
            rejected_frames=node.rejected_frames,
            service_samples=svc.samples,
            service_timeouts=svc.timeouts,
            service_rejected_frames=sum(asdict(svc.rejected).values()),
            nan_commands=svc.nan_commands,
            recorder_dropped=dropped),
        faults=_faults(scenario, svc),
        fault_status_changes=_fault_changes(svc),
        mcap=str(record) if record is not None else None,
        profile=profile,
    )
