"""The campaign as a user meets it (``ehfdi campaign --commissioned``; docs/campaign.md,
"Commissioned axes"): each drawn axis is commissioned by its own commissioning run,
learns its normal behaviour from healthy runs of its own, and is then judged on seeded
runs that were not used for learning, with each threshold variant.

Per axis, from its seed: the true plant (every set of the service's config, realism
included: ``draw.draw_plant``), the learning runs' trajectories (``draw.draw_trajectory``)
and the judged runs (``draw.draw_run`` of seeds of the axis's own, their plant replaced by
the axis's). The commissioning and learning runs go through the in-process closed loop with
the service's per-sample log entries kept (``ehfdi/harness.py``), so the same pure steps as
``ehfdi commission`` apply: identification, the standstill tests' analysis, learning.
"""

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ehfdi.axis_profile import AxisProfile, merged_config
from ehfdi.campaign.draw import draw_plant, draw_run, draw_trajectory
from ehfdi.campaign.report import summarise
from ehfdi.campaign.run import RunOutcome, judge, simulate
from ehfdi.commission import commissioning_config, learning_config
from ehfdi.harness import run_closed_loop
from ehfdi.results import Figure
from ehfdi.scenario import Scenario
from service.config import ServiceConfig, load_service_config
from sim_node.params import PlantOverrides

#: the variants judged: the seed's adaptive robust thresholds, and the CUSUM on the learnt
#: normal behaviour
VARIANTS = ("adaptive", "learnt")
#: how the judged runs decide and act (``--test-modes``): ``seed``, no active tests and
#: every isolation acted on (the seed's design); ``never``, no tests and only confirmed
#: isolations acted on (two detectors agreeing); ``on_detection`` and ``at_dwell``, the
#: active standstill tests (docs/fdi.md) and confirmed-only accommodation
TEST_MODES = ("seed", "never", "on_detection", "at_dwell")
#: the judged runs' seeds of axis a: a * SEED_STRIDE + 1 ... (no two axes share one)
SEED_STRIDE = 1000
#: the length of one learning run [s] (the campaign's run length)
LEARN_S = 24.0


@dataclass(frozen=True, slots=True)
class AxisOutcome:
    axis_seed: int
    supply_sensor: bool
    refused: str | None
    """Why the axis could not be commissioned (None: it was)."""
    commissioning_s: float
    """CPU-side wall time of commissioning and learning [s]."""
    runs: dict[str, tuple[RunOutcome, ...]]
    """Per variant, the judged runs."""
    profile: dict[str, Any]
    goal_samples: dict[str, tuple[tuple[str, bool], ...]] = dataclasses.field(
        default_factory=dict)
    """Per variant, (goal, met) of each first fault a detection goal covers."""


#: the detection goals: (class, sizes it covers, within [s]); the sizes relative to the
#: axis's own healthy value where the class is a factor of it (air, valve gain)
DETECTION_GOALS: dict[str, tuple[tuple[str, ...], Any, float]] = {
    "internal_leakage_3e-12_within_2s": (("internal_leakage",), lambda x: x >= 3e-12, 2.0),
    "air_0.6x_within_2s": (("air",), lambda x: x <= 0.6, 2.0),
    "valve_gain_0.8x_within_2s": (("valve_gain",), lambda x: x <= 0.8, 2.0),
    "bias_50kPa_within_3s": (("p1_bias", "p2_bias"), lambda x: abs(x) >= 5e4, 3.0),
    "drift_0.5mm_per_s_within_3s": (("position_drift",), lambda x: abs(x) >= 5e-4, 3.0),
}
#: status changes (detection, isolation, cleared) a fault episode may take: detected,
#: isolated, and cleared when the fault goes
MAX_STATUS_CHANGES = 3


def status_changes(run: RunOutcome) -> int:
    """The fault status changes of the run from its first fault's onset on."""
    onset = run.faults[0].onset_s if run.faults else math.inf
    return sum(1 for t, kind, _ in run.events
               if t >= onset and kind in ("detection", "isolation", "cleared"))


def _relative_size(fault_class: str, magnitude: float | None, size: float,
                   plant: PlantOverrides, base: ServiceConfig) -> float:
    """A fault's size as its goal reads it: air as the bulk modulus over the axis's own,
    a valve-gain loss as the flow gain's factor, the others as drawn."""
    if fault_class == "air" and magnitude is not None:
        return magnitude / (plant.bulk_modulus_pa or base.model.bulk_modulus_pa.nominal)
    if fault_class == "valve_gain" and magnitude is not None:
        return magnitude
    return size


def goal_samples(runs: list[tuple[Any, RunOutcome]], plant: PlantOverrides,
                 base: ServiceConfig) -> tuple[tuple[str, bool], ...]:
    """(goal, met) of every first fault of the runs a detection goal covers."""
    out = []
    for drawn, outcome in runs:
        if not outcome.faults:
            continue
        f, d = outcome.faults[0], drawn.faults[0]
        rel = _relative_size(f.fault_class, d.magnitude, f.size, plant, base)
        for goal, (classes, covers, within) in DETECTION_GOALS.items():
            if f.fault_class in classes and covers(rel):
                out.append((goal, f.detected_s is not None
                            and f.detected_s - f.onset_s <= within))
    return tuple(out)


def axis_plant(axis_seed: int, cfg: ServiceConfig) -> tuple[PlantOverrides, np.random.Generator]:
    """The axis's true plant and the generator its learning trajectories come from."""
    rng = np.random.default_rng(np.random.SeedSequence([20261224, axis_seed]))
    return draw_plant(rng, cfg), rng


def commission_axis(axis_seed: int, base: ServiceConfig, supply_sensor: bool,
                    learn_runs: int) -> AxisProfile | str:
    """Commission the drawn axis: its commissioning run, identification and standstill
    analysis, then ``learn_runs`` healthy learning runs and the normal behaviour learnt
    from them. The profile, or why the axis could not be commissioned."""
    from ehfdi.commission import profile_from_commissioning, profile_with_learning

    plant, rng = axis_plant(axis_seed, base)
    cfg, duration = commissioning_config(base)
    scenario = Scenario(f"axis{axis_seed}-commissioning", duration_s=duration, seed=axis_seed,
                        trajectory=cfg.trajectory, plant=plant, supply_sensor=supply_sensor)
    run = run_closed_loop(scenario, cfg, service_samples=True)
    assert run.samples is not None
    profile = profile_from_commissioning(cfg, run.samples, f"axis{axis_seed}-commissioning")
    if isinstance(profile, str):
        return profile
    samples = []
    for k in range(learn_runs):
        trajectory, _ = draw_trajectory(rng)
        learn_cfg = learning_config(base, profile, trajectory)
        sc = Scenario(f"axis{axis_seed}-learn{k + 1}", duration_s=LEARN_S,
                      seed=axis_seed * SEED_STRIDE + 500 + k, trajectory=trajectory, plant=plant,
                      supply_sensor=supply_sensor)
        learnt = run_closed_loop(sc, learn_cfg, service_samples=True)
        assert learnt.samples is not None
        samples.append(learnt.samples)
    return profile_with_learning(merged_config(base, profile), profile, samples,
                                 [f"axis{axis_seed}-learn{k + 1}" for k in range(learn_runs)])


def mode_config(cfg: ServiceConfig, variant: str, mode: str) -> ServiceConfig:
    """``cfg`` with the threshold variant and the test mode of :data:`TEST_MODES`."""
    tests = "never" if mode == "seed" else mode
    return dataclasses.replace(
        cfg, fdi=dataclasses.replace(cfg.fdi, variant=variant, active_tests=tests),  # type: ignore[arg-type]
        accommodation=dataclasses.replace(cfg.accommodation, confirmed_only=mode != "seed"))


def run_key(variant: str, mode: str) -> str:
    """The key of a variant's runs in a test mode (the seed mode keeps the variant's name)."""
    return variant if mode == "seed" else f"{variant}/{mode}"


def run_axis(axis_seed: int, config_path: str | None, supply_sensor: bool, learn_runs: int,
             runs_per_axis: int, variants: tuple[str, ...] = VARIANTS,
             modes: tuple[str, ...] = ("seed",)) -> AxisOutcome:
    """One axis commissioned and judged (top level: the cluster calls it)."""
    base = load_service_config(config_path)
    t0 = time.perf_counter()
    profile = commission_axis(axis_seed, base, supply_sensor, learn_runs)
    spent = time.perf_counter() - t0
    if isinstance(profile, str):
        return AxisOutcome(axis_seed, supply_sensor, profile, spent, {}, {})
    plant, _ = axis_plant(axis_seed, base)
    commissioned = merged_config(base, profile)
    runs: dict[str, tuple[RunOutcome, ...]] = {}
    goals: dict[str, tuple[tuple[str, bool], ...]] = {}
    # the runs drawn with the base config: the same faults for every variant, sized on
    # the datasheet's sets, not on the commissioned ones
    drawn_runs = []
    for j in range(1, runs_per_axis + 1):
        drawn = draw_run(axis_seed * SEED_STRIDE + j, base)
        drawn_runs.append(dataclasses.replace(drawn, scenario=dataclasses.replace(
            drawn.scenario, plant=plant, supply_sensor=supply_sensor)))
    for variant in variants:
        for mode in modes:
            cfg = mode_config(commissioned, variant, mode)
            judged = [(d, judge(d, cfg, simulate(d, cfg))) for d in drawn_runs]
            key = run_key(variant, mode)
            runs[key] = tuple(o for _, o in judged)
            goals[key] = goal_samples(judged, plant, base)
    return AxisOutcome(axis_seed, supply_sensor, None, spent, runs,
                       {"service": profile.service, "commissioning": profile.commissioning},
                       goals)


def false_alarm_bound_per_hour(false_alarms: int, healthy_s: float) -> float | None:
    """The 95 % upper bound of the false-alarm rate [1/h]: with none seen in T seconds,
    3 / T (the Poisson count whose probability of giving 0 is 5 %: -ln 0.05 = 3.0); with
    n seen, the chi-square bound chi2(0.95, 2n + 2) / 2 / T."""
    if healthy_s <= 0.0:
        return None
    from scipy.stats import chi2

    events = 0.5 * float(chi2.ppf(0.95, 2 * false_alarms + 2))
    return events / healthy_s * 3600.0


def summarise_axes(axes: list[AxisOutcome]) -> dict[str, Any]:
    """Per supply mode and variant: the campaign's summary of the judged runs, the false
    alarms' 95 % bound, and the axes that could not be commissioned."""
    out: dict[str, Any] = {}
    for supply in sorted({a.supply_sensor for a in axes}, reverse=True):
        mine = [a for a in axes if a.supply_sensor == supply]
        mode: dict[str, Any] = {
            "axes": len(mine), "refused": {a.axis_seed: a.refused for a in mine if a.refused},
            "commissioning_s_median": float(np.median([a.commissioning_s for a in mine]))}
        for variant in sorted({v for a in mine for v in a.runs}):
            runs = [r for a in mine for r in a.runs.get(variant, ())]
            s = summarise(runs)
            s["false_alarm_bound_per_hour"] = false_alarm_bound_per_hour(
                s["false_alarms"], s["monitored_before_faults_s"])
            s["false_alarm_axes"] = sorted({a.axis_seed for a in mine for r in a.runs.get(
                variant, ()) if r.false_alarms})
            changes = [status_changes(r) for r in runs if r.faults]
            s["status_changes_max"] = max(changes, default=0)
            s["test_motion_max_m"] = max((r.test_motion_m for r in runs), default=0.0)
            s["tests_run"] = sum(len(r.test_outcomes) for r in runs)
            outcomes: dict[str, int] = {}
            for r in runs:
                for detail in r.test_outcomes:
                    kind, outcome = detail.split()[:2]
                    outcomes[f"{kind} {outcome}"] = outcomes.get(f"{kind} {outcome}", 0) + 1
            s["test_outcomes"] = dict(sorted(outcomes.items()))
            s["harmful_runs"] = sum(1 for r in runs if r.harm)
            drift = [r.believed_gap_m for r in runs
                     if r.faults and r.faults[0].fault_class == "position_drift"
                     and abs(r.faults[0].size) >= 5e-4 and r.believed_gap_m is not None]
            s["drift_believed_gap_max_m"] = max(drift, default=None)
            s["runs_over_status_changes"] = sum(c > MAX_STATUS_CHANGES for c in changes)
            samples = [g for a in mine for g in a.goal_samples.get(variant, ())]
            s["detection_goals"] = {
                goal: {"runs": sum(1 for g, _ in samples if g == goal),
                       "met_share": (sum(ok for g, ok in samples if g == goal)
                                     / max(1, sum(1 for g, _ in samples if g == goal)))}
                for goal in DETECTION_GOALS}
            mode[variant] = s
        out["supply_measured" if supply else "no_supply_sensor"] = mode
    return out


def fmt(x: float | None, f: str = "{:.3g}") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f.format(x)


#: the goals table's rows: (figure, goal, the summary's figure and whether it is met)
def goal_rows(mode: dict[str, Any], variant: str) -> list[tuple[str, str, str, bool | None]]:
    s = mode[variant]
    healthy, alarms = s["monitored_before_faults_s"], s["false_alarms"]
    rows: list[tuple[str, str, str, bool | None]] = [
        ("false alarms in healthy time", "0 in >= 1e5 s (bar: 0 in >= 3e4 s)",
         f"{alarms} in {healthy:.0f} s (95 % bound {fmt(s['false_alarm_bound_per_hour'])}/h)",
         # too little healthy time to tell: neither met nor missed
         False if alarms else (True if healthy >= 1e5 else None)),
        ("status changes per fault episode", "<= 3 in every run",
         f"max {s['status_changes_max']}, {s['runs_over_status_changes']} runs above",
         s["runs_over_status_changes"] == 0)]
    for goal, g in s["detection_goals"].items():
        rows.append((goal.replace("_", " "), ">= 95 %",
                     f"{fmt(100 * g['met_share'], '{:.0f}')} % of {g['runs']}" if g["runs"]
                     else "no run", g["met_share"] >= 0.95 if g["runs"] else None))
    accuracy = {c: v["isolation_accuracy_above_floor"] for c, v in s["classes"].items()}
    known = [a for a in accuracy.values() if a is not None]
    rows.append(("isolation right, every class above its floor", ">= 90 %",
                 ", ".join(f"{c} {fmt(100 * a, '{:.0f}')} %" for c, a in accuracy.items()
                           if a is not None), min(known) >= 0.9 if known else None))
    rows.append(("accommodation harm (tracking > 1.1x the unaccommodated twin)", "0 runs",
                 f"{s['harmful_runs']} runs", s["harmful_runs"] == 0))
    rows.append(("a test's axis motion", "<= 0.5 mm in every run",
                 f"max {s['test_motion_max_m'] * 1e3:.2f} mm over {s['tests_run']} tests",
                 s["test_motion_max_m"] <= 5e-4))
    gap = s["drift_believed_gap_max_m"]
    rows.append(("drift >= 0.5 mm/s: true axis from the believed position before the hold",
                 "<= 2 mm", "no run" if gap is None else f"max {gap * 1e3:.2f} mm",
                 None if gap is None else gap <= 2e-3))
    return rows


def markdown(summary: dict[str, Any]) -> str:
    """The goals table per supply mode and variant."""
    out = []
    for mode_name, mode in summary.items():
        out.append(f"## {mode_name.replace('_', ' ')}: {mode['axes']} axes, "
                   f"{len(mode['refused'])} not commissioned, commissioning "
                   f"{mode['commissioning_s_median']:.1f} s median per axis\n")
        for variant in [k for k in mode if isinstance(mode[k], dict) and "runs" in mode[k]
                        and k != "refused"]:
            out.append(f"\n### thresholds: {variant} ({mode[variant]['runs']} judged runs)\n\n"
                       "| figure | goal | measured | met |\n|---|---|---|---|\n")
            for figure, goal, measured, met in goal_rows(mode, variant):
                mark = "-" if met is None else ("yes" if met else "no")
                out.append(f"| {figure} | {goal} | {measured} | {mark} |\n")
            tests = mode[variant].get("test_outcomes")
            if tests:
                out.append("\nactive tests: " + ", ".join(f"{k} {v}" for k, v in tests.items())
                           + "\n")
        out.append("\n")
    return "".join(out)


SHIPPED = ("supply_measured", "adaptive/on_detection")
"""The (supply mode, variant/test mode) of the figures the README heads with: a supply
transducer, the adaptive thresholds and the active tests on detection (config/service.yaml
``fdi.active_tests``)."""


def _percent(share: float | None) -> float | None:
    return None if share is None else round(100.0 * share, 1)


def variant_figures(mode_name: str, mode: dict[str, Any], variant: str,
                    headline: bool = False) -> list[Figure]:
    """The goal figures of one supply mode and variant (key ``MODE.VARIANT.figure``)."""
    s = mode[variant]
    where = f"{mode_name.replace('_', ' ')}, {variant}"
    key = f"{mode_name}.{variant}"
    # as goal_rows judges them (a summary written before a figure existed lacks it)
    alarms, healthy = s["false_alarms"], s["monitored_before_faults_s"]
    alarms_met = False if alarms else (True if healthy >= 1e5 else None)
    harmful = s.get("harmful_runs", s["harm"])
    accuracy = [v["isolation_accuracy_above_floor"] for v in s["classes"].values()
                if v["isolation_accuracy_above_floor"] is not None]
    worst = min(accuracy, default=None)
    out = [
        Figure(f"{key}.false_alarms_per_hour", f"false alarms per hour of healthy time ({where})",
               s["false_alarms_per_hour"], "1/h", "0 in >= 1e5 s (bar: 0 in >= 3e4 s)",
               alarms_met, headline),
        Figure(f"{key}.false_alarms", f"false alarms in {s['monitored_before_faults_s']:.0f} s "
               f"of healthy time ({where})", s["false_alarms"], "alarms"),
        Figure(f"{key}.false_alarm_bound_per_hour",
               f"false-alarm rate, 95 % upper bound ({where})",
               s["false_alarm_bound_per_hour"], "1/h"),
        Figure(f"{key}.limit_cycles", f"runs with a limit cycle, of {s['runs']} ({where})",
               s["limit_cycles"], "runs", "0 runs", s["limit_cycles"] == 0),
        Figure(f"{key}.status_changes_max",
               f"status changes per fault episode, largest ({where})", s["status_changes_max"],
               "changes", f"<= {MAX_STATUS_CHANGES} in every run",
               s["runs_over_status_changes"] == 0),
        Figure(f"{key}.isolation_accuracy_worst_class",
               f"isolation right above the floor, worst class ({where})", _percent(worst), "%",
               ">= 90 %", None if worst is None else worst >= 0.9, headline),
        Figure(f"{key}.harmful_runs", f"accommodation harm: runs tracking > 1.1x the "
               f"unaccommodated twin, of {s['accommodated_runs']} accommodated ({where})",
               harmful, "runs", "0 runs", harmful == 0, headline),
        Figure(f"{key}.second_fault_detection", f"second faults of another class detected "
               f"({where})", _percent(s["second_fault_detection_rate"]), "%"),
        Figure(f"{key}.safe_stops", f"safe stops, of {s['runs']} runs ({where})",
               s["safe_stops"], "runs"),
    ]
    for goal, g in s["detection_goals"].items():
        out.append(Figure(f"{key}.{goal}", f"{goal.replace('_', ' ')}, of {g['runs']} runs "
                          f"({where})", _percent(g["met_share"]) if g["runs"] else None, "%",
                          ">= 95 %", g["met_share"] >= 0.95 if g["runs"] else None))
    if s.get("tests_run"):
        motion = s["test_motion_max_m"]
        out.append(Figure(f"{key}.test_motion_max_mm", f"a test's axis motion, largest over "
                          f"{s['tests_run']} tests ({where})", round(motion * 1e3, 3), "mm",
                          "<= 0.5 mm in every run", motion <= 5e-4))
    return out


def commissioned_figures(summary: dict[str, Any]) -> list[Figure]:
    """Every supply mode's and variant's goal figures of a commissioned campaign's
    summary (:func:`summarise_axes`); the shipped combination's marked as headline."""
    out: list[Figure] = []
    for mode_name, mode in summary.items():
        out.append(Figure(f"{mode_name}.commissioning_s_median",
                          f"commissioning per axis, median ({mode_name.replace('_', ' ')})",
                          round(mode["commissioning_s_median"], 2), "s"))
        out.append(Figure(f"{mode_name}.refused", f"axes not commissioned, of {mode['axes']} "
                          f"({mode_name.replace('_', ' ')})", len(mode["refused"]), "axes"))
        for variant in [k for k in mode if isinstance(mode[k], dict) and "runs" in mode[k]
                        and k != "refused"]:
            out += variant_figures(mode_name, mode, variant, (mode_name, variant) == SHIPPED)
    return out
