"""Monte Carlo evaluation of the service's fault detection and isolation, in-process
(no bus): the same pure pipeline the service runs, stepped against the simulator.

Each run draws the simulator's true healthy parameters inside the service's uncertainty
sets (docs/reference_plant.md) from its seed, injects the scenario's faults and records, for
both threshold variants, the first detection, the isolation and the identified size.
"""

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from statistics import median

import numpy as np

from ehfdi.harness import run_closed_loop
from ehfdi.scenario import Scenario, load_scenario
from service.config import Bounds, ModelConfig, ServiceConfig, load_service_config
from service.fdi.decision import DETECTORS, Detector
from service.pipeline import Pipeline
from sim_node.faults import load_catalogue
from sim_node.params import PlantOverrides

#: the threshold variants every evaluation compares (plus ``learnt`` when the config has
#: a learnt table, docs/normal_behaviour.md)
VARIANTS = ("adaptive", "fixed")


def draw_plant(seed: int, model: ModelConfig | None = None) -> PlantOverrides:
    """Healthy truth for one Monte Carlo run: m, beta_e, k_q (as a factor), C_tm and b
    uniform inside the service's sets (``model``: config/service.yaml's by default; the
    randomized campaign, ``ehfdi campaign``, draws every set and the realism as well)."""
    m = model if model is not None else load_service_config().model
    rng = np.random.default_rng(10_000 + seed)
    kq = m.flow_gain_m3_per_s_sqrt_pa

    def uniform(b: Bounds) -> float:
        return float(rng.uniform(b.min, b.max))
    return PlantOverrides(
        mass_kg=uniform(m.mass_kg),
        bulk_modulus_pa=uniform(m.bulk_modulus_pa),
        flow_gain_factor=float(rng.uniform(kq.min / kq.nominal, kq.max / kq.nominal)),
        internal_leakage_m3_per_s_pa=uniform(m.internal_leakage_m3_per_s_pa),
        viscous_damping_n_s_per_m=uniform(m.viscous_damping_n_s_per_m),
    )


@dataclass(frozen=True, slots=True)
class VariantOutcome:
    detected_s: float | None
    isolated_as: str
    isolation_s: float | None
    size: float
    detected_by: Detector | None = None
    """The detector that raised the detection."""
    residual_alarm_s: float | None = None
    """The first alarm of the variant's ARSR residuals alone (their thresholds compared
    like for like: the other detectors are the same in both variants)."""


@dataclass(frozen=True, slots=True)
class RunOutcome:
    scenario: str
    seed: int
    onset_s: float | None
    expected: str
    true_size: float | None
    duration_s: float
    variants: dict[str, VariantOutcome]
    tracking_rms_m: float
    rms_post_m: float | None = None
    rms_ratio_to_healthy: float | None = None
    accommodated: str | None = None
    saturation_after_accommodation_s: float | None = None


@dataclass(frozen=True, slots=True)
class RunSpec:
    scenario: str
    seed: int
    service_config: str | None = None
    duration_s: float | None = None
    magnitude: float | None = None
    accommodation: bool = True
    healthy_reference: bool = False
    #: an axis profile applied over the service config; the runs' plant is then that axis
    #: (the datasheet plant, or the campaign's draw of ``plant_seed``), not a draw per run
    axis_profile: str | None = None
    plant_seed: int | None = None


def _expected(scenario: Scenario) -> tuple[str, float | None, float | None]:
    """(expected isolation, true size, onset) of a scenario's first fault."""
    if not scenario.faults:
        return "NONE", None, None
    f = scenario.faults[0]
    spec = scenario.schedule()[0].spec
    expected = "UNKNOWN"
    if f.id is not None:
        expected = load_catalogue()[f.id].expected.name
    return expected, spec.magnitude, f.onset_s


def _simulate(sc: Scenario, cfg: ServiceConfig) -> tuple[Pipeline, np.ndarray, np.ndarray]:
    """Closed loop without a bus: the pipeline, the true tracking error and |u| per sample."""
    run = run_closed_loop(sc, cfg)
    assert run.pipeline is not None
    return run.pipeline, run.error_m, np.abs(run.command)


def longest_saturation_s(mag: np.ndarray, t0_s: float, period_s: float = 1e-3) -> float:
    """Longest run of saturated commands (|u| >= 0.999) from t0_s on, in seconds."""
    sat = mag[round(t0_s / period_s):] >= 0.999
    best = cur = 0
    for s in sat:
        cur = cur + 1 if s else 0
        best = max(best, cur)
    return best * period_s


def _rms_from(err: np.ndarray, t0_s: float, period_s: float = 1e-3) -> float | None:
    e = err[round(t0_s / period_s):]
    return float(np.sqrt(np.mean(e * e))) if e.size else None


def run_one(spec: RunSpec) -> RunOutcome:
    """One seeded Monte Carlo run (top level so that a process pool can call it)."""
    base = load_scenario(spec.scenario)
    faults = base.faults
    if spec.magnitude is not None and faults:
        faults = (dataclasses.replace(faults[0], magnitude=spec.magnitude), *faults[1:])
    cfg: ServiceConfig = load_service_config(spec.service_config)
    plant = draw_plant(spec.seed, cfg.model)
    if spec.axis_profile is not None:
        from ehfdi.axis_profile import load_axis_profile, merged_config
        from ehfdi.cli.commission import drawn_plant

        plant = drawn_plant(spec.plant_seed, cfg)
        cfg = merged_config(cfg, load_axis_profile(spec.axis_profile))
    sc = dataclasses.replace(base, seed=spec.seed, plant=plant,
                             faults=faults, duration_s=spec.duration_s or base.duration_s)
    cfg = dataclasses.replace(
        cfg, trajectory=sc.trajectory,
        fdi=dataclasses.replace(cfg.fdi, compare_variants=True),
        accommodation=dataclasses.replace(cfg.accommodation,
                                          enabled=cfg.accommodation.enabled and spec.accommodation))
    pipe, err, mag = _simulate(sc, cfg)
    assert pipe.monitor is not None, "evaluation needs fdi.enabled"
    expected, true_size, onset = _expected(sc)
    det = pipe.monitor.status(cfg.fdi.variant).detection_time_s
    rms_post = ratio = None
    if onset is not None and det is not None and det >= onset:
        rms_post = _rms_from(err, det + 1.0)
        if spec.healthy_reference and rms_post is not None:
            _, err_h, _ = _simulate(dataclasses.replace(sc, faults=()), cfg)
            ref = _rms_from(err_h, det + 1.0)
            ratio = rms_post / ref if ref else None
    outcomes = {}
    for v in pipe.monitor.variants:  # with a learnt table: learnt as well
        d = pipe.monitor.decision[v]
        s = d.earlier[0] if d.earlier else d.status  # the first fault's decision
        outcomes[v] = VariantOutcome(s.detection_time_s, s.isolated.name, s.isolation_time_s,
                                     float(s.size), d.detected_by, d.first_alarm_s.get(Detector.RESIDUAL))
    acc = pipe.accommodating.name if pipe.accommodating is not None else None
    t_acc = pipe.accommodation_started_s
    sat_s = longest_saturation_s(mag, t_acc) if t_acc is not None else None
    return RunOutcome(sc.name, spec.seed, onset, expected, true_size, sc.duration_s, outcomes,
                      _rms_from(err, 2.0) or math.nan, rms_post, ratio, acc, sat_s)


def summarise(runs: list[RunOutcome]) -> dict[str, dict[str, dict[str, object]]]:
    """Per scenario and variant: detection rate, delays, isolation accuracy, false alarms."""
    out: dict[str, dict[str, dict[str, object]]] = {}
    for name in dict.fromkeys(r.scenario for r in runs):
        group = [r for r in runs if r.scenario == name]
        out[name] = {}
        for v in group[0].variants:
            delays, iso_ok, false_alarms, detected, sizes = [], 0, 0, 0, []
            res_delays, res_false, detectors = [], 0, dict.fromkeys(DETECTORS, 0)
            for r in group:
                o = r.variants[v]
                ra = o.residual_alarm_s
                if ra is not None and (r.onset_s is None or ra < r.onset_s):
                    res_false += 1
                elif ra is not None and r.onset_s is not None:
                    res_delays.append(ra - r.onset_s)
                if o.detected_s is not None and (r.onset_s is None or o.detected_s < r.onset_s):
                    false_alarms += 1
                    continue
                if r.onset_s is None or o.detected_s is None:
                    continue
                detected += 1
                delays.append(o.detected_s - r.onset_s)
                if o.detected_by is not None:
                    detectors[o.detected_by] += 1
                if o.isolated_as == r.expected:
                    iso_ok += 1
                    if r.true_size:
                        sizes.append(o.size / r.true_size)
            faulty = group[0].onset_s is not None
            hours = sum(r.duration_s if r.onset_s is None else r.onset_s for r in group) / 3600.0
            posts = [r.rms_post_m for r in group if r.rms_post_m is not None]
            ratios = [r.rms_ratio_to_healthy for r in group if r.rms_ratio_to_healthy is not None]
            out[name][v] = {
                "runs": len(group),
                "rms_post_m": median(posts) if posts else None,
                "rms_post_max_m": max(posts) if posts else None,
                "rms_ratio_to_healthy": median(ratios) if ratios else None,
                "rms_ratio_to_healthy_max": max(ratios) if ratios else None,
                "accommodated": sorted({r.accommodated or "NONE" for r in group}),
                "longest_saturation_after_accommodation_s": max(
                    (r.saturation_after_accommodation_s for r in group
                     if r.saturation_after_accommodation_s is not None), default=None),
                "detection_rate": detected / len(group) if faulty else None,
                "delay_median_s": median(delays) if delays else None,
                "delay_max_s": max(delays) if delays else None,
                "isolation_accuracy": iso_ok / len(group) if faulty else None,
                "false_alarms": false_alarms,
                "detected_by": {k: n for k, n in detectors.items() if n},
                "residual_detection_rate": len(res_delays) / len(group) if faulty else None,
                "residual_delay_median_s": median(res_delays) if res_delays else None,
                "residual_false_alarms": res_false,
                "false_alarms_per_hour": false_alarms / hours if hours > 0 else None,
                "monitored_hours": hours,
                "size_ratio_median": median(sizes) if sizes else None,
                "size_ratio_range": [min(sizes), max(sizes)] if sizes else None,
                "expected": group[0].expected,
                "isolated_as": sorted({r.variants[v].isolated_as for r in group}),
            }
    return out


def markdown_table(summary: dict[str, dict[str, dict[str, object]]]) -> str:
    def f(x: object, fmt: str = "{:.3f}") -> str:
        return "-" if x is None else fmt.format(x)

    lines = ["| scenario | variant | runs | detection rate | delay median [s] | delay max [s] | "
             "first detector | isolation accuracy | size / truth (median) | false alarms | "
             "false alarms / h | residuals alone: rate | residuals alone: delay median [s] | "
             "residuals alone: false alarms |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, per in summary.items():
        for v, s in per.items():
            by = s["detected_by"]
            assert isinstance(by, dict)
            first = ", ".join(f"{k} {n}" for k, n in by.items()) or "-"
            lines.append(
                f"| {name} | {v} | {s['runs']} | {f(s['detection_rate'], '{:.0%}')} | "
                f"{f(s['delay_median_s'])} | {f(s['delay_max_s'])} | {first} | "
                f"{f(s['isolation_accuracy'], '{:.0%}')} | {f(s['size_ratio_median'], '{:.2f}')} | "
                f"{s['false_alarms']} | {f(s['false_alarms_per_hour'], '{:.2f}')} | "
                f"{f(s['residual_detection_rate'], '{:.0%}')} | {f(s['residual_delay_median_s'])} | "
                f"{s['residual_false_alarms']} |")
    return "\n".join(lines) + "\n"


def scenario_label(name_or_path: str) -> str:
    p = Path(name_or_path)
    return p.stem if p.suffix in (".yaml", ".yml") else name_or_path
