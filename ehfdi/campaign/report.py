"""The campaign's summary: per fault class and over all runs, and the goals table."""

import math
from typing import Any

import numpy as np

from dbc.catalogue import Family
from ehfdi.campaign.draw import FAULT_CLASSES
from ehfdi.campaign.run import DETECT_WITHIN_S, FaultOutcome, RunOutcome
from ehfdi.results import Figure

#: the component classes whose isolation accuracy is a goal
COMPONENT_CLASSES = tuple(c.name for c in FAULT_CLASSES if c.family != Family.SENSOR)
FLOOR_SHARE = 0.95
"""The detectability floor: the smallest size from which this share of runs is detected
within DETECT_WITHIN_S."""


def _quantile(values: list[float], q: float) -> float | None:
    return float(np.quantile(values, q)) if values else None


def detectability_floor(outcomes: list[FaultOutcome]) -> float | None:
    """The smallest drawn size s such that at least FLOOR_SHARE of the runs of size >= s were
    detected within DETECT_WITHIN_S of the onset (None: never reached)."""
    ranked = sorted(outcomes, key=lambda o: abs(o.size))
    if len(ranked) < 5:
        return None
    hits = [o.detected_s is not None and o.detected_s - o.onset_s <= DETECT_WITHIN_S for o in ranked]
    for i in range(len(ranked) - 4):  # at least 5 runs above the candidate
        tail = hits[i:]
        if sum(tail) >= FLOOR_SHARE * len(tail):
            return abs(ranked[i].size)
    return None


def class_summary(name: str, outcomes: list[FaultOutcome]) -> dict[str, Any]:
    first = [o for o in outcomes if not o.second]
    detected = [o for o in first if o.detected_s is not None]
    delays = [o.detected_s - o.onset_s for o in detected if o.detected_s is not None]
    step_delays = [o.detected_s - o.onset_s for o in detected
                   if o.detected_s is not None and o.ramp_s == 0.0]
    floor = detectability_floor(first)
    above = [o for o in first if floor is not None and abs(o.size) >= floor]
    ratios = [o.identified_size / o.true_size for o in first
              if o.correct and o.identified_size is not None and o.true_size]
    second = [o for o in outcomes if o.second]
    return {
        "class": name,
        "runs": len(first),
        "detection_rate": len(detected) / len(first) if first else None,
        "delay_median_s": _quantile(delays, 0.5),
        "delay_p95_s": _quantile(delays, 0.95),
        "step_delay_median_s": _quantile(step_delays, 0.5),
        "isolation_accuracy": sum(o.correct for o in first) / len(first) if first else None,
        "isolation_accuracy_above_floor": (sum(o.correct for o in above) / len(above)
                                           if above else None),
        "size_ratio_median": _quantile(ratios, 0.5),
        "size_ratio_p95": _quantile(ratios, 0.95),
        "detectability_floor": floor,
        "second_faults": len(second),
        "second_detected": sum(o.detected_s is not None for o in second),
        "isolated_as": sorted({o.isolated_as or "NONE" for o in first}),
    }


def summarise(runs: list[RunOutcome]) -> dict[str, Any]:
    """Per class, and over all runs: false alarms, limit cycles, harm, safe stops."""
    by_class: dict[str, list[FaultOutcome]] = {c.name: [] for c in FAULT_CLASSES}
    for r in runs:
        for f in r.faults:
            by_class[f.fault_class].append(f)
    hours = sum(r.monitored_before_fault_s for r in runs) / 3600.0
    healthy = [r for r in runs if not r.faults]
    second = [f for r in runs for f in r.faults if f.second]
    accommodated = [r for r in runs if r.harm is not None]
    return {
        "runs": len(runs),
        "healthy_runs": len(healthy),
        "monitored_before_faults_s": hours * 3600.0,
        "false_alarms": sum(r.false_alarms for r in runs),
        "false_alarms_per_hour": sum(r.false_alarms for r in runs) / hours if hours else None,
        "limit_cycles": sum(r.limit_cycle for r in runs),
        "limit_cycle_seeds": [r.seed for r in runs if r.limit_cycle][:50],
        "safe_stops": sum(r.safe_stop for r in runs),
        "accommodated_runs": len(accommodated),
        "harm": sum(bool(r.harm) for r in accommodated),
        "harm_seeds": [r.seed for r in accommodated if r.harm][:50],
        "second_faults": len(second),
        "second_fault_detection_rate": (sum(f.detected_s is not None for f in second) / len(second)
                                        if second else None),
        "classes": {name: class_summary(name, fs) for name, fs in by_class.items()},
        "sensor_goals": sensor_goals(by_class),
    }


#: the sensor goals' sizes: pressure biases from this size [Pa], drifts from this
#: rate [m/s], drift detection within this long [s], leakage ramps of these lengths [s]
BIAS_GOAL_PA = 5e4
DRIFT_GOAL_M_PER_S = 5e-4
DRIFT_WITHIN_S = 3.0
LEAK_RAMP_S = (0.5, 4.0)


def sensor_goals(by_class: dict[str, list[FaultOutcome]]) -> dict[str, Any]:
    """The sensor goals' figures, on the first faults of their classes."""
    biases = [o for c in ("p1_bias", "p2_bias") for o in by_class[c]
              if not o.second and abs(o.size) >= BIAS_GOAL_PA]
    drifts = [o for o in by_class["position_drift"]
              if not o.second and abs(o.size) >= DRIFT_GOAL_M_PER_S]
    ramps = [o for o in by_class["internal_leakage"]
             if not o.second and LEAK_RAMP_S[0] <= o.ramp_s <= LEAK_RAMP_S[1]]
    return {
        "bias_runs": len(biases),
        "bias_isolated_right": (sum(o.correct for o in biases) / len(biases)) if biases else None,
        "bias_isolated_as_drift": sum(o.isolated_as == "POSITION_SENSOR_DRIFT" for o in biases),
        "drift_runs": len(drifts),
        "drift_detected_in_time": (sum(o.detected_s is not None
                                       and o.detected_s - o.onset_s <= DRIFT_WITHIN_S
                                       for o in drifts) / len(drifts)) if drifts else None,
        "leak_ramp_runs": len(ramps),
        "leak_ramp_isolated_right": (sum(o.correct for o in ramps) / len(ramps)) if ramps else None,
    }


def goals(summary: dict[str, Any]) -> list[tuple[str, str, str, bool | None]]:
    """(figure, goal, measured, met) rows of the campaign's goals table (docs/campaign.md)."""
    classes = summary["classes"]
    accuracy = [classes[c]["isolation_accuracy_above_floor"] for c in COMPONENT_CLASSES]
    step = [classes[c]["step_delay_median_s"] for c in COMPONENT_CLASSES]
    floor = classes["internal_leakage"]["detectability_floor"]
    second = summary["second_fault_detection_rate"]
    seconds = summary["monitored_before_faults_s"]

    def fmt(x: float | None, f: str = "{:.3g}") -> str:
        return "-" if x is None else f.format(x)
    worst_acc = min((a for a in accuracy if a is not None), default=None)
    worst_step = max((d for d in step if d is not None), default=None)
    return [
        ("false alarms, healthy time and before onsets", "0 in >= 10 000 s",
         f"{summary['false_alarms']} in {seconds:.0f} s", summary["false_alarms"] == 0 and seconds >= 1e4),
        ("limit cycles", "0 runs", f"{summary['limit_cycles']} of {summary['runs']}",
         summary["limit_cycles"] == 0),
        ("isolation accuracy per component class, above the floor", ">= 95 %",
         "worst " + fmt(worst_acc, "{:.0%}"), worst_acc is not None and worst_acc >= 0.95),
        ("detection delay, step component faults, median", "<= 0.3 s",
         "worst class " + fmt(worst_step, "{:.3f} s"), worst_step is not None and worst_step <= 0.3),
        ("second fault of another class detected", ">= 95 %", fmt(second, "{:.0%}"),
         second is not None and second >= 0.95),
        ("accommodation harm", "0 runs", f"{summary['harm']} of {summary['accommodated_runs']}",
         summary["harm"] == 0),
        ("detectability floor, internal leakage", "<= 1e-12 m^3/(s Pa)", fmt(floor),
         floor is not None and floor <= 1e-12),
        *sensor_goal_rows(summary["sensor_goals"], fmt),
    ]


def sensor_goal_rows(g: dict[str, Any], fmt: Any) -> list[tuple[str, str, str, bool | None]]:
    """The sensor goals' rows: pressure biases, drifts, leakage ramps (the rows that need a
    reference mark or the truth of the offset at a hold are measured by the tests, not
    here: the campaign's axes have no mark)."""
    bias, drift, ramp = g["bias_isolated_right"], g["drift_detected_in_time"], g["leak_ramp_isolated_right"]
    return [
        (f"pressure bias >= {BIAS_GOAL_PA / 1e3:g} kPa isolated as that sensor's bias",
         ">= 95 %, never as drift",
         f"{fmt(bias, '{:.0%}')} of {g['bias_runs']}, {g['bias_isolated_as_drift']} as drift",
         bias is not None and bias >= 0.95 and g["bias_isolated_as_drift"] == 0),
        (f"position drift >= {DRIFT_GOAL_M_PER_S * 1e3:g} mm/s detected within "
         f"{DRIFT_WITHIN_S:g} s", ">= 95 %", f"{fmt(drift, '{:.0%}')} of {g['drift_runs']}",
         drift is not None and drift >= 0.95),
        (f"leakage ramps ({LEAK_RAMP_S[0]:g}-{LEAK_RAMP_S[1]:g} s) isolated as internal leakage",
         ">= 95 %", f"{fmt(ramp, '{:.0%}')} of {g['leak_ramp_runs']}",
         ramp is not None and ramp >= 0.95),
    ]


def markdown(summary: dict[str, Any]) -> str:
    rows = ["| figure | goal | measured | met |", "|---|---|---|---|"]
    for figure, goal, measured, met in goals(summary):
        rows.append(f"| {figure} | {goal} | {measured} | {'yes' if met else 'no'} |")
    rows += ["", "| class | runs | detected | delay median / p95 [s] | isolated correctly "
             "(above the floor) | size ratio median / p95 | floor | second faults detected |",
             "|---|---|---|---|---|---|---|---|"]

    def f(x: float | None, fmt: str = "{:.3g}") -> str:
        return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else fmt.format(x)
    for c in summary["classes"].values():
        rows.append(
            f"| {c['class']} | {c['runs']} | {f(c['detection_rate'], '{:.0%}')} | "
            f"{f(c['delay_median_s'], '{:.3f}')} / {f(c['delay_p95_s'], '{:.3f}')} | "
            f"{f(c['isolation_accuracy'], '{:.0%}')} ({f(c['isolation_accuracy_above_floor'], '{:.0%}')}) | "
            f"{f(c['size_ratio_median'], '{:.2f}')} / {f(c['size_ratio_p95'], '{:.2f}')} | "
            f"{f(c['detectability_floor'])} | {c['second_detected']} of {c['second_faults']} |")
    rows.append("")
    rows.append(f"{summary['runs']} runs ({summary['healthy_runs']} healthy); false alarms "
                f"{summary['false_alarms']}; limit cycles {summary['limit_cycles']}; safe stops "
                f"{summary['safe_stops']}; accommodated {summary['accommodated_runs']}, harm "
                f"{summary['harm']}")
    return "\n".join(rows) + "\n"


def campaign_figures(summary: dict[str, Any]) -> list[Figure]:
    """The goals table's rows as figures (the measured text as the value), and the
    numbers behind them."""
    out = [Figure(f"goal.{index}", figure, measured, "", goal, met)
           for index, (figure, goal, measured, met) in enumerate(goals(summary), 1)]
    out += [
        Figure("false_alarms_per_hour", "false alarms per hour of healthy time",
               summary["false_alarms_per_hour"], "1/h"),
        Figure("limit_cycles", f"runs with a limit cycle, of {summary['runs']}",
               summary["limit_cycles"], "runs", "0 runs", summary["limit_cycles"] == 0),
        Figure("harm", f"accommodated runs with harm, of {summary['accommodated_runs']}",
               summary["harm"], "runs", "0 runs", summary["harm"] == 0),
        Figure("safe_stops", f"safe stops, of {summary['runs']} runs", summary["safe_stops"], "runs"),
    ]
    for c in summary["classes"].values():
        acc = c["isolation_accuracy_above_floor"]
        out.append(Figure(f"{c['class']}.isolation_accuracy_above_floor",
                          f"{c['class'].replace('_', ' ')}: isolated right above the floor",
                          None if acc is None else round(100 * acc, 1), "%"))
        out.append(Figure(f"{c['class']}.delay_median_s",
                          f"{c['class'].replace('_', ' ')}: detection delay, median",
                          c["delay_median_s"], "s"))
    return out
