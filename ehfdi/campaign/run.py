"""Running one campaign run and judging what the service made of it.

A run without bus trouble goes through the in-process closed loop (``ehfdi/harness.py``);
one with bus trouble through both nodes frame by frame with lossy channels
(``ehfdi/frame_loop.py``). Judged from the simulator's truth and the service's events:
per injected fault detection, delay, isolation, identified size; false alarms; limit
cycles; safe stops; and, when the service accommodated, the harm (the same seed run again
with accommodation off: accommodated tracking more than ``HARM_RATIO`` worse is harm).
"""

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ehfdi.campaign.draw import CLASSES, BusTrouble, CampaignRun, draw_run
from ehfdi.frame_loop import BusFrame, Fate, outage, random_delay, random_loss, run_frame_loop
from ehfdi.harness import ClosedLoopRun, run_closed_loop
from service.config import ServiceConfig, load_service_config
from service.events import EventKind, ServiceEvent

HARM_RATIO = 1.1
"""Accommodated tracking RMS above this multiple of the unaccommodated one is harm."""
OSCILLATION_HZ = 10.0
OSCILLATION_RMS = 0.3
"""A limit cycle: in some 1 s window the command's content above ``OSCILLATION_HZ`` has an
RMS above this (30 % of the full command; healthy runs show 0.05-0.07, the limit cycles
seen 0.8-0.9), or the command is saturated in more than ``SATURATION_SHARE`` of the run."""
SATURATION_SHARE = 0.01
DETECT_WITHIN_S = 2.0


@dataclass(frozen=True, slots=True)
class FaultOutcome:
    fault_class: str
    size: float
    true_size: float | None
    """The size in the isolated fault's unit, from the truth (None for a stuck sensor)."""
    onset_s: float
    ramp_s: float
    detected_s: float | None
    isolated_as: str | None
    isolated_s: float | None
    identified_size: float | None
    correct: bool
    second: bool


@dataclass(frozen=True, slots=True)
class RunOutcome:
    seed: int
    trajectory: str
    bus_trouble: bool
    faults: tuple[FaultOutcome, ...]
    false_alarms: int
    monitored_before_fault_s: float
    limit_cycle: bool
    max_oscillation_rms: float
    saturated_share: float
    safe_stop: bool
    accommodated: str | None
    harm: bool | None
    """None when the service did not accommodate."""
    rms_m: float
    rms_accommodated_m: float | None
    rms_unaccommodated_m: float | None
    events: tuple[tuple[float, str, str], ...]
    #: the active tests' largest reading motion [m] (0: none ran) and their outcomes
    test_motion_m: float = 0.0
    test_outcomes: tuple[str, ...] = ()
    #: the largest distance of the true rod from the position the service believed,
    #: before the axis was held (a position drift's figure) [m]; None: not measured (a
    #: run frame by frame)
    believed_gap_m: float | None = None


def oscillation_rms(command: np.ndarray, period_s: float = 1e-3) -> float:
    """The largest RMS, over 1 s windows, of the command's content above OSCILLATION_HZ."""
    n = round(1.0 / period_s)
    worst = 0.0
    freqs = np.fft.rfftfreq(n, period_s)
    high = freqs > OSCILLATION_HZ
    for k0 in range(0, command.size - n + 1, n // 2):
        spectrum = np.fft.rfft(command[k0:k0 + n])
        power = np.sum(np.abs(spectrum[high]) ** 2) * 2.0 / (n * n)
        worst = max(worst, math.sqrt(power))
    return worst


@dataclass(frozen=True, slots=True)
class Simulated:
    """What one run gave: the true tracking error, the applied command, the events, and
    (in-process runs) the active tests' largest motion and the believed position's gap."""

    error_m: np.ndarray
    command: np.ndarray
    events: list[tuple[float, ServiceEvent]]
    test_motion_m: float = 0.0
    believed_gap_m: float | None = None


def simulate(run: CampaignRun, cfg: ServiceConfig) -> Simulated:
    """One run, in process or frame by frame."""
    if run.bus is None:
        r = run_closed_loop(run.scenario, cfg)
        motion = max((t.motion_m for t in r.pipeline.test_reports), default=0.0) if (
            r.pipeline is not None) else 0.0
        return Simulated(r.error_m, r.command, list(r.events), motion, _gap(r))
    to_service, to_node = _fates(run.bus, run.seed)
    fr = run_frame_loop(run.scenario, service=cfg, to_service=to_service, to_node=to_node)
    return Simulated(fr.error_m, fr.command, fr.events)


def _gap(r: "ClosedLoopRun") -> float:
    """max |believed - true| up to the first safe stop (the hold), from 2 s on."""
    if r.believed_m is None:
        return 0.0
    stop = next((t for t, e in r.events if e.kind is EventKind.SAFE_STOP), None)
    end = r.t_s.size if stop is None else int(np.searchsorted(r.t_s, stop)) + 1
    start = int(np.searchsorted(r.t_s, 2.0))
    gap = np.abs(r.believed_m[start:end] - r.position_m[start:end])
    return float(np.nanmax(gap)) if gap.size else 0.0


def _fates(bus: BusTrouble, seed: int) -> tuple[Fate, Fate]:
    lossy = random_loss(bus.loss, seed)
    late = random_delay(bus.delay_share, 3, seed + 1)
    cut = outage(round(bus.outage_start_s / 1e-3), round(bus.outage_s / 1e-3))

    def to_service(k: int, frame: BusFrame) -> int | None:
        for fate in (cut, lossy, late):
            d = fate(k, frame)
            if d is None or d > 0:
                return d
        return 0

    def to_node(k: int, frame: BusFrame) -> int | None:
        return None if cut(k, frame) is None or lossy(k, frame) is None else 0
    return to_service, to_node


def _true_size(run: CampaignRun, index: int) -> float | None:
    f = run.faults[index]
    c = CLASSES[f.fault_class]
    if c.name == "valve_gain":
        drawn = run.scenario.plant.flow_gain_factor or 1.0
        return drawn * (f.magnitude or 0.0)
    return f.magnitude


def _judge_faults(run: CampaignRun,
                  decisions: list[tuple[float, ServiceEvent]]) -> list[FaultOutcome]:
    out = []
    for i, f in enumerate(run.faults):
        end = run.faults[i + 1].onset_s if i + 1 < len(run.faults) else math.inf
        mine = [(t, e) for t, e in decisions if f.onset_s <= t < end]
        detected = next((t for t, e in mine if e.kind in (EventKind.DETECTION, EventKind.ISOLATION)), None)
        # the last isolation of the fault's window: an active test may re-isolate it
        iso = next(((t, e) for t, e in reversed(mine) if e.kind is EventKind.ISOLATION), None)
        expected = CLASSES[f.fault_class].expected.name
        out.append(FaultOutcome(
            f.fault_class, f.size, _true_size(run, i), f.onset_s, f.ramp_s, detected,
            iso[1].detail if iso else None, iso[0] if iso else None,
            iso[1].value if iso else None, iso is not None and iso[1].detail == expected, i > 0))
    return out


def judge(run: CampaignRun, cfg: ServiceConfig, sim: Simulated) -> RunOutcome:
    error_m, command, events = sim.error_m, sim.command, sim.events
    decisions = [(t, e) for t, e in events if e.kind not in (EventKind.COMM_FAULT, EventKind.SERVICE_STATE)]
    first_onset = run.faults[0].onset_s if run.faults else run.scenario.duration_s
    false_alarms = sum(1 for t, e in decisions if e.kind is EventKind.DETECTION and t < first_onset)
    acc = next(((t, e) for t, e in decisions if e.kind is EventKind.ACCOMMODATION_ON), None)
    rms_acc = rms_unacc = None
    harm: bool | None = None
    if acc is not None:
        k0 = round(acc[0] / 1e-3)
        rms_acc = float(np.sqrt(np.mean(error_m[k0:] ** 2)))
        off = dataclasses.replace(cfg, accommodation=dataclasses.replace(cfg.accommodation, enabled=False))
        e_off = simulate(run, off).error_m
        rms_unacc = float(np.sqrt(np.mean(e_off[k0:] ** 2)))
        harm = rms_acc > HARM_RATIO * rms_unacc
    osc = oscillation_rms(command[round(2.0 / 1e-3):])
    sat = float(np.mean(np.abs(command) >= 0.999))
    return RunOutcome(
        run.seed, run.trajectory, run.bus is not None, tuple(_judge_faults(run, decisions)),
        false_alarms, first_onset, osc > OSCILLATION_RMS or sat > SATURATION_SHARE, osc, sat,
        any(e.kind is EventKind.SAFE_STOP for _, e in decisions),
        acc[1].detail if acc else None, harm, float(np.sqrt(np.mean(error_m[2000:] ** 2))),
        rms_acc, rms_unacc, tuple((round(t, 4), str(e.kind), e.detail) for t, e in decisions),
        sim.test_motion_m,
        tuple(e.detail for _, e in decisions if e.kind is EventKind.ACTIVE_TEST),
        sim.believed_gap_m)


def run_one(seed: int, config_path: str | None = None, supply_sensor: bool = True) -> RunOutcome:
    """The campaign run of ``seed`` (top level: a process pool calls it); ``supply_sensor``
    False: the node has no supply transducer."""
    cfg = load_service_config(config_path)
    run = draw_run(seed, cfg)
    if not supply_sensor:
        run = dataclasses.replace(run, scenario=dataclasses.replace(run.scenario,
                                                                    supply_sensor=False))
    return judge(run, cfg, simulate(run, cfg))
