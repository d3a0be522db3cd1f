"""False alarms per hour of healthy time and a leakage's detection delay, variant adaptive
(worst-case thresholds) against learnt (the learnt normal behaviour's CUSUMs), on drawn
off-datasheet axes (docs/normal_behaviour.md, "Measured").

Per seed: an axis drawn from every set of config/service.yaml (realism included, as the
campaign draws it); the normal behaviour learnt from ``--learn`` healthy runs of it, judged
on ``--judge`` other healthy runs (other noise, same working cycle), then one run with an
internal leakage of ``--leak`` from ``--onset``. All variants run side by side on the same
samples (compare_variants), the accommodation off (a false alarm must not stop the run).
Prints one JSON line per seed and a summary.

    PYTHONPATH=. python scripts/normal_behaviour_fa.py --seeds 1 2 3 4 5 6 [--result NAME | --no-result]

The figures go to ``results/normal_behaviour_fa.json`` (ehfdi/results.py).
"""

import argparse
import dataclasses
import json
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from ehfdi.campaign.draw import draw_plant, draw_run
from ehfdi.harness import run_closed_loop
from ehfdi.results import Figure, add_result_options, result_name, write_result
from ehfdi.scenario import Scenario, ScenarioFault
from service.commissioning.normal import learn_normal_behaviour
from service.config import ServiceConfig, load_service_config
from service.fdi.decision import Detector
from service.trajectory import TrajectoryConfig
from sim_node.params import PlantOverrides

TRAJECTORY = TrajectoryConfig(kind="sine", amplitude_m=0.05, frequency_hz=0.5, taper_s=1.0)
VARIANTS = ("adaptive", "fixed", "learnt")
SOURCES = ["service/fdi", "service/commissioning/normal.py", "service/normal_config.py",
           "service/pipeline.py", "ehfdi/campaign/draw.py", "ehfdi/harness.py", "sim_node",
           "config/service.yaml"]


def totals(out: list[dict[str, Any]]) -> dict[str, Any]:
    """Over the seeds, per variant: first alarms per detector per hour, axes with any, and
    the leakage's detection delays."""
    hours = sum(o["healthy_hours"] for o in out)
    summary: dict[str, Any] = {"healthy_hours": hours, "seeds": len(out)}
    for v in VARIANTS:
        per_det: Counter[str] = Counter()
        for o in out:
            for k, r in o["first_alarms_per_hour"].get(v, {}).items():
                per_det[k] += round(r * o["healthy_hours"])
        delays = [o["leak"][v]["detection_delay_s"] for o in out
                  if o["leak"].get(v, {}).get("detection_delay_s") is not None]
        summary[v] = {
            "first_alarms_per_hour": {k: round(n / hours, 1) for k, n in per_det.items()},
            "first_alarms_per_hour_total": round(sum(per_det.values()) / hours, 2) if hours else None,
            "axes_with_any": sum(bool(o["first_alarms_per_hour"].get(v)) for o in out),
            "leak_detected": len(delays),
            "leak_delay_median_s": float(np.median(delays)) if delays else None,
        }
    return summary


def figures(summary: dict[str, Any]) -> list[Figure]:
    figs = []
    for v in VARIANTS:
        s = summary[v]
        where = f"{v}, {summary['seeds']} drawn axes, {summary['healthy_hours']:.3f} h healthy"
        figs += [
            Figure(f"{v}.first_alarms_per_hour", f"runs' first alarms per hour, all detectors "
                   f"({where})", s["first_alarms_per_hour_total"], "1/h"),
            Figure(f"{v}.axes_with_any", f"axes with any false alarm, of {summary['seeds']} ({v})",
                   s["axes_with_any"], "axes"),
            Figure(f"{v}.leak_delay_median_s", f"leakage run: first detection minus the onset, "
                   f"median over the {s['leak_detected']} of {summary['seeds']} detected "
                   f"(negative: an alarm before the onset) ({v})", s["leak_delay_median_s"], "s"),
        ]
    return figs


def axis_of(seed: int, cfg: ServiceConfig, campaign: bool) -> tuple[PlantOverrides,
                                                                     TrajectoryConfig]:
    """The axis of ``seed`` and its working cycle: the campaign's run of that seed (its
    plant and reference), or a plant drawn the same way on the reference sine."""
    if campaign:
        sc = draw_run(seed, cfg).scenario
        return sc.plant, sc.trajectory
    return draw_plant(np.random.default_rng(np.random.SeedSequence([7, seed])), cfg), TRAJECTORY


def run(axis: tuple[PlantOverrides, TrajectoryConfig], noise_seed: int, duration_s: float,
        cfg: ServiceConfig, faults: tuple[ScenarioFault, ...] = ()) -> Any:
    plant, trajectory = axis
    sc = Scenario(f"axis-{noise_seed}", duration_s=duration_s, seed=noise_seed,
                  trajectory=trajectory, plant=plant, faults=faults)
    return run_closed_loop(sc, dataclasses.replace(cfg, trajectory=trajectory),
                           service_samples=True)


def judged_config(cfg: ServiceConfig, table: dict[str, Any] | None) -> ServiceConfig:
    fdi = dataclasses.replace(cfg.fdi, compare_variants=True, normal_behaviour=table)
    return dataclasses.replace(cfg, fdi=fdi, accommodation=dataclasses.replace(
        cfg.accommodation, enabled=False))


def one_seed(a: tuple[int, int, int, float, float, float, bool]) -> dict[str, Any]:
    seed, learn, judge, duration, leak, onset, campaign = a
    cfg = load_service_config()
    plant = axis_of(seed, cfg, campaign)
    table = learn_normal_behaviour(cfg, [run(plant, 100 * seed + i, duration, cfg).samples
                                         for i in range(learn)])
    jc = judged_config(cfg, table)
    first: dict[str, Counter[str]] = {}
    learnt_alarms: Counter[str] = Counter()
    judged, hours = 0, 0.0
    for i in range(judge):
        mon = run(plant, 100 * seed + 50 + i, duration, jc).pipeline.monitor
        hours += duration / 3600.0
        for v, d in mon.decision.items():
            first.setdefault(v, Counter()).update(k.value for k in d.first_alarm_s)
        learnt_alarms.update(a[1] for a in mon.normal.alarms)
        judged += mon.normal.judged_blocks
    fault = ScenarioFault(id="L1", magnitude=leak, onset_s=onset)
    mon = run(plant, 100 * seed + 99, duration, jc, (fault,)).pipeline.monitor
    delays = {}
    for v, d in mon.decision.items():
        t = d.first_alarm_s.get(Detector.RESIDUAL)
        det = d.status.detection_time_s
        delays[v] = {"detection_delay_s": None if det is None else round(det - onset, 3),
                     "residual_delay_s": None if t is None else round(t - onset, 3)}
    return {"seed": seed, "healthy_hours": hours,
            "first_alarms_per_hour": {v: {k: round(n / hours, 1) for k, n in c.items()}
                                      for v, c in first.items()},
            "learnt_cusum_alarms": dict(learnt_alarms),
            "learnt_covered_s": judged * table["block_samples"] * cfg.runtime.period_s,
            "regions_learnt": sum(r["blocks"] >= cfg.fdi.normal.min_blocks
                                  for r in table["residuals"]["p1"]["regions"].values()),
            "leak": delays}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6])
    p.add_argument("--learn", type=int, default=3, help="healthy runs learnt from per axis")
    p.add_argument("--judge", type=int, default=4, help="healthy runs judged per axis")
    p.add_argument("--duration", type=float, default=60.0, help="run length [s]")
    p.add_argument("--leak", type=float, default=3e-12, help="internal leakage [m^3/(s Pa)]")
    p.add_argument("--onset", type=float, default=30.0, help="leakage onset [s]")
    p.add_argument("--campaign", action="store_true",
                   help="each seed's axis and reference as the campaign draws them (else the "
                   "reference sine, 50 mm 0.5 Hz)")
    add_result_options(p, "normal_behaviour_fa")
    a = p.parse_args()
    with ProcessPoolExecutor() as pool:
        out = list(pool.map(one_seed, [(s, a.learn, a.judge, a.duration, a.leak, a.onset,
                                        a.campaign)
                                       for s in a.seeds]))
    for o in out:
        print(json.dumps(o))
    hours = sum(o["healthy_hours"] for o in out)
    for v in ("adaptive", "fixed", "learnt"):
        seeds_alarmed = sum(bool(o["first_alarms_per_hour"].get(v)) for o in out)
        per_det: Counter[str] = Counter()
        for o in out:
            for k, r in o["first_alarms_per_hour"].get(v, {}).items():
                per_det[k] += round(r * o["healthy_hours"])
        print(f"{v:8s}: {hours:.3f} h healthy; runs' first alarms per detector per hour "
              f"{ {k: round(n / hours, 1) for k, n in per_det.items()} }; "
              f"axes with any: {seeds_alarmed}/{len(out)}")
    target = result_name(a)
    if target is not None:
        write_result(target, figures(totals(out)), script="scripts/normal_behaviour_fa.py",
                     sources=SOURCES, data={"seeds": a.seeds, "learn": a.learn, "judge": a.judge,
                                            "duration_s": a.duration, "leak": a.leak,
                                            "onset_s": a.onset, "campaign": a.campaign,
                                            "summary": totals(out), "per_seed": out})


if __name__ == "__main__":
    main()
