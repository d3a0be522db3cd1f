"""The Foxglove layout ``config/foxglove/ehfdi.json`` (docs/live_view.md), made from the log's
topics (service/recording/schemas.py) and the service config's parameter sets: the same
layout for a live connection (``--live``) and for an MCAP log opened in Foxglove.

Three tabs: the supervision (each residual against its threshold, the tracking error, the
fault status and the events), the estimates (each ARC estimate on an axis spanning its set:
an estimate at the top or bottom edge sits at its bound) and the active standstill tests
(their state, kind and permission, and the report of each finished test).

``python -m ehfdi.foxglove_layout [--config SERVICE.yaml] [--out PATH]`` writes it (default:
the shipped config, into ``config/foxglove/ehfdi.json``); ``tests/ehfdi/test_foxglove_layout.py``
checks that the file is what this makes and that every message path in it exists in its
topic's schema.
"""

import argparse
import json
from pathlib import Path
from typing import Any

from service.config import ServiceConfig, load_service_config
from service.model import THETA_NAMES, ScaledModel
from service.recording import schemas

LAYOUT_PATH = Path(__file__).resolve().parent.parent / "config" / "foxglove" / "ehfdi.json"
SAMPLE = schemas.TOPIC_SAMPLE

Panel = dict[str, Any]

_THETA_LABELS = {
    "theta1_mass": "mass / (A1 S_c)", "theta_b_damping": "viscous damping / (A1 S_c)",
    "theta_c_coulomb": "Coulomb friction / (A1 S_c)", "theta2_force": "lumped force / (A1 S_c)",
    "theta_beta": "bulk modulus / nominal", "theta_q": "bulk modulus x flow gain / nominal"}


def _series(path: str, label: str) -> dict[str, Any]:
    return {"value": path, "enabled": True, "timestampMethod": "receiveTime", "label": label}


def plot(title: str, series: list[tuple[str, str]], y_range: tuple[float, float] | None = None
         ) -> Panel:
    """A time plot of ``series`` (message path, label); ``y_range``: its fixed y axis."""
    cfg: Panel = {"foxglovePanelTitle": title, "paths": [_series(p, lb) for p, lb in series],
                  "showLegend": True, "legendDisplay": "top", "showXAxisLabels": True,
                  "showYAxisLabels": True, "isSynced": True, "xAxisVal": "timestamp"}
    if y_range is not None:
        cfg["minYValue"], cfg["maxYValue"] = y_range
    return cfg


def states(title: str, series: list[tuple[str, str]]) -> Panel:
    """A state-transitions panel of ``series`` (message path, label)."""
    return {"foxglovePanelTitle": title, "isSynced": True,
            "paths": [{"value": p, "label": lb, "timestampMethod": "receiveTime"}
                      for p, lb in series]}


def _residuals() -> dict[str, Panel]:
    out = {}
    for channel, unit in (("p1", "P1"), ("p2", "P2"), ("velocity", "velocity")):
        base = f"{SAMPLE}.residuals.{channel}"
        out[f"Plot!residual_{channel}"] = plot(
            f"{unit} residual against its threshold",
            [(f"{base}.residual", "residual"), (f"{base}.threshold", "threshold")])
    return out


def supervision_panels() -> dict[str, Panel]:
    """Residuals against thresholds, tracking error, fault status, events."""
    return {
        **_residuals(),
        "Plot!tracking_error": plot("tracking error z1 [m]", [(f"{SAMPLE}.z1_m", "z1 [m]")]),
        "Plot!position": plot("position: reference and measured [m]", [
            (f"{SAMPLE}.reference.position_m", "reference [m]"),
            (f"{SAMPLE}.measurement.position_m", "measured [m]")]),
        "Indicator!fault_alarm": {
            "foxglovePanelTitle": "fault alarm", "path": f"{SAMPLE}.fault.alarm",
            "style": "bulb", "fallbackColor": "#2e7d32", "fallbackLabel": "no alarm",
            "rules": [{"operator": "=", "rawValue": "true", "color": "#c62828",
                       "label": "alarm"}]},
        "StateTransitions!fault_status": states("fault status", [
            (f"{SAMPLE}.fault.detected_class", "detected class"),
            (f"{SAMPLE}.fault.isolated", "isolated"),
            (f"{SAMPLE}.accommodation.state", "accommodation"),
            (f"{SAMPLE}.comm_fault", "communication"),
            (f"{SAMPLE}.service_state", "service state")]),
        "RawMessages!events": {"foxglovePanelTitle": "last event",
                               "topicPath": schemas.TOPIC_EVENTS, "expansion": "all"},
    }


def estimate_panels(cfg: ServiceConfig) -> dict[str, Panel]:
    """Each ARC estimate on a y axis spanning its set (the config's bounds, as the
    controller's projection uses them)."""
    theta = ScaledModel(cfg.model, cfg.arc.pressure_scale_pa).theta
    out = {}
    for i, name in enumerate(THETA_NAMES):
        lo, hi = float(theta.lower[i]), float(theta.upper[i])
        out[f"Plot!{name}"] = plot(
            f"{name}: {_THETA_LABELS[name]}, set [{lo:.4g}, {hi:.4g}]",
            [(f"{SAMPLE}.theta.{name}", name)], (lo, hi))
    return out


def test_panels() -> dict[str, Panel]:
    """The active standstill tests: state, kind, permission; the finished tests' reports."""
    return {
        "StateTransitions!active_tests": states("active standstill tests", [
            (f"{SAMPLE}.fault.test_state", "test state"),
            (f"{SAMPLE}.active_test.kind", "test running or wanted"),
            (f"{SAMPLE}.active_test.permitted", "machine permits a test")]),
        "Table!test_reports": {"foxglovePanelTitle": "finished tests",
                               "topicPath": schemas.TOPIC_ACTIVE_TEST},
    }


def _split(direction: str, ids: list[str]) -> Any:
    """A mosaic of ``ids`` side by side (``row``) or one above the other (``column``)."""
    if len(ids) == 1:
        return ids[0]
    half = len(ids) // 2
    return {"direction": direction, "first": _split(direction, ids[:half]),
            "second": _split(direction, ids[half:]), "splitPercentage": 100 * half / len(ids)}


def _grid(ids: list[str], columns: int) -> Any:
    rows = [ids[k:k + columns] for k in range(0, len(ids), columns)]
    return _split("column", [_split("row", r) for r in rows]) if len(rows) > 1 \
        else _split("row", rows[0])


def layout(cfg: ServiceConfig) -> dict[str, Any]:
    """The whole layout (Foxglove's layout JSON: panels by id, the tabs' mosaics)."""
    tabs = [("Supervision", supervision_panels(), 3), ("Estimates", estimate_panels(cfg), 3),
            ("Active tests", test_panels(), 1)]
    config_by_id: dict[str, Panel] = {}
    tab_items = []
    for title, panels, columns in tabs:
        config_by_id.update(panels)
        tab_items.append({"title": title, "layout": _grid(list(panels), columns)})
    config_by_id["Tab!ehfdi"] = {"activeTabIdx": 0, "tabs": tab_items}
    return {"configById": config_by_id, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1.0}, "layout": "Tab!ehfdi"}


def layout_text(cfg: ServiceConfig) -> str:
    return json.dumps(layout(cfg), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", help="service YAML whose sets the estimates' axes span "
                    "(default config/service.yaml)")
    ap.add_argument("--out", type=Path, default=LAYOUT_PATH, help=f"default {LAYOUT_PATH}")
    args = ap.parse_args(argv)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(layout_text(load_service_config(args.config)))
    print(f"layout written to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
