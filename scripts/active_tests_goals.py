"""The active tests' goals per test mode, from the JSON a commissioned campaign wrote with
every run (``ehfdi campaign --commissioned --test-modes ... --json FILE``): internal leakage
of 1e-12 and more found by the null hold, internal against external leakage as the tests
decided it, pressure biases of 50 kPa and more (isolated right, isolated as a drift),
position drifts of 0.5 mm/s and more (isolated right; the true rod's distance from the
believed position before the hold, in-process runs), second faults, harm, test motion.

    python scripts/active_tests_goals.py campaign.json [--json goals.json] [--result NAME]

``--result NAME`` writes the goals as figures to ``results/NAME.json`` (ehfdi/results.py);
the campaign's own figures are in the file ``ehfdi campaign --result`` wrote.
"""

import argparse
import json
from pathlib import Path
from typing import Any

from ehfdi.results import Figure, write_result

Run = dict[str, Any]
LEAKS = ("internal_leakage", "external_leakage_1", "external_leakage_2")
LEAK_FAULTS = ("INTERNAL_LEAKAGE", "EXTERNAL_LEAKAGE_1", "EXTERNAL_LEAKAGE_2")


def _first(run: Run, classes: tuple[str, ...], at_least: float = 0.0) -> bool:
    f = run["faults"][0] if run["faults"] else None
    return f is not None and f["fault_class"] in classes and abs(f["size"]) >= at_least


def _verdicts(run: Run) -> list[list[str]]:
    """The tests' decided verdicts of a run: [kind, outcome, fault]."""
    return [d.split() for d in run["test_outcomes"]
            if d.split()[1] in ("CONFIRMED", "REISOLATED")]


def mode_goals(runs: list[Run]) -> dict[str, Any]:
    internal = [r for r in runs if _first(r, ("internal_leakage",), 1e-12)]
    leaks = [r for r in runs if _first(r, LEAKS)]
    decided = []
    for r in leaks:
        v = [x for x in _verdicts(r) if x[2] in LEAK_FAULTS]
        if v:
            decided.append((v[0][2] == "INTERNAL_LEAKAGE")
                           == (r["faults"][0]["fault_class"] == "internal_leakage"))
    bias = [r for r in runs if _first(r, ("p1_bias", "p2_bias"), 5e4)]
    drift = [r for r in runs if _first(r, ("position_drift",), 5e-4)]
    gaps = [r["believed_gap_m"] for r in drift
            if r["believed_gap_m"] is not None and not r["bus_trouble"]]
    second = [f for r in runs for f in r["faults"] if f["second"]]
    return {
        "internal >= 1e-12: runs": len(internal),
        "internal >= 1e-12: found by the null hold": sum(
            any(x[0] == "NULL_HOLD" and x[2] == "INTERNAL_LEAKAGE" for x in _verdicts(r))
            for r in internal),
        "internal >= 1e-12: isolated right": sum(r["faults"][0]["correct"] for r in internal),
        "leakage runs": len(leaks),
        "leakage runs a test decided": len(decided),
        "internal against external right, of those": sum(decided),
        "bias >= 50 kPa: runs": len(bias),
        "bias: isolated right": sum(r["faults"][0]["correct"] for r in bias),
        "bias: isolated as a drift": sum(r["faults"][0]["isolated_as"] == "POSITION_SENSOR_DRIFT"
                                         for r in bias),
        "drift >= 0.5 mm/s: runs": len(drift),
        "drift: isolated right": sum(r["faults"][0]["correct"] for r in drift),
        "drift: in-process runs": len(gaps),
        "drift: within 2 mm of the believed position": sum(g <= 2e-3 for g in gaps),
        "drift: largest distance [mm]": round(max(gaps) * 1e3, 2) if gaps else None,
        "second faults": len(second),
        "second faults isolated right": sum(f["correct"] for f in second),
        "accommodated runs": sum(r["harm"] is not None for r in runs),
        "harmful runs": sum(bool(r["harm"]) for r in runs),
        "largest test motion [mm]": round(max(r["test_motion_m"] for r in runs) * 1e3, 3),
        "safe stops": sum(r["safe_stop"] for r in runs),
        "false alarms": sum(r["false_alarms"] for r in runs),
    }


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name.lower()).strip("_")


def figures(result: dict[str, dict[str, Any]]) -> list[Figure]:
    """Every test mode's goal counts as figures (key ``goals.MODE.NAME``)."""
    out = []
    for mode, g in result.items():
        for name, value in g.items():
            unit = "mm" if "[mm]" in name else ("" if value is None else "runs")
            if name in ("second faults", "second faults isolated right", "false alarms"):
                unit = "faults" if name.startswith("second") else "alarms"
            out.append(Figure(f"goals.{mode}.{_slug(name)}",
                              f"{name.replace(' [mm]', '')} ({mode})", value, unit))
    return out


def goals(campaign: dict[str, Any]) -> dict[str, dict[str, Any]]:
    keys = sorted({k for a in campaign["outcomes"] for k in a["runs"]})
    return {k: mode_goals([r for a in campaign["outcomes"] for r in a["runs"].get(k, ())])
            for k in keys}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("campaign", help="a commissioned campaign's JSON with every run")
    ap.add_argument("--json", metavar="PATH", help="write the goals as JSON")
    ap.add_argument("--result", metavar="NAME", help="write the goals to results/NAME.json")
    args = ap.parse_args()
    result = goals(json.loads(Path(args.campaign).read_text()))
    for key, g in result.items():
        print(key)
        for name, value in g.items():
            print(f"  {name}: {value}")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    if args.result:
        write_result(args.result, figures(result), script="scripts/active_tests_goals.py",
                     sources=["service/active_tests", "ehfdi/campaign"],
                     data={"campaign": args.campaign, "goals": result})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
