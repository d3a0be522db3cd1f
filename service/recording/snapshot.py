"""What the recorder takes from the service per sample, and how it becomes JSON.

:func:`take` runs on the 1 kHz hot path: it only copies references to immutable results
and a handful of floats into a tuple (a few microseconds). :func:`sample_record` and
:func:`bls_record` run in the writer process (service/recording/writer.py) and build the
JSON objects of ``schemas.SAMPLE`` / ``schemas.BLS``. The events come from the service
node (``ServiceNode.events``, derived once in the pipeline and the node).
"""

import math
from typing import TYPE_CHECKING, Any

from service.model import THETA_NAMES
from service.recording.records import ControlSnapshot, FaultSnapshot, ResultSnapshot, Snapshot

if TYPE_CHECKING:
    from service.fdi.bls import Fit, WindowResult
    from service.fdi.identification import Estimates
    from service.node import ServiceNode

_NO_CHANNELS = (0.0, 0.0, False) * 3


def num(x: float) -> float | None:
    """A JSON number, or None for NaN/inf (JSON has no NaN)."""
    return float(x) if math.isfinite(x) else None


def fnum(x: float) -> float:
    """A JSON number where one is required: NaN/inf become 0.0 (never in practice)."""
    return float(x) if math.isfinite(x) else 0.0


def take(node: "ServiceNode") -> Snapshot:
    """Hot path: the per-sample state of ``node`` after a sensor frame."""
    p = node.pipeline
    arc = p.arc
    mon = p.monitor
    if mon is not None:
        chans: tuple[Any, ...] = mon.channels(node.cfg.fdi.variant)
        drift = mon.drift_mean
    else:
        chans, drift = _NO_CHANNELS, None
    if arc is not None:
        comp = arc.compensation
        ctl = ControlSnapshot(arc.theta_hat.tolist(), arc.u_n, arc.u_r, arc.frozen,
                              comp.kind if comp else "none", comp.blend if comp else 0.0,
                              float(comp.theta_f) if comp else 0.0)
    else:
        ctl = ControlSnapshot(p.theta_hat.tolist(), 0.0, 0.0, False, "none", 0.0, 0.0)
    acc = p.accommodating.name if p.accommodating is not None else "NONE"
    r, ref, m = node.last_result, p.last_reference, p.last_measurement
    assert r is not None and ref is not None and m is not None
    f = r.fault
    fault = None if f is None else FaultSnapshot(
        f.alarm, f.detected_class.name, f.isolated.name, float(f.size), f.detection_time_s,
        f.isolation_time_s, float(f.confidence))
    # plain numbers and strings only: the record is pickled to the writer process
    return Snapshot(node.t_s, ResultSnapshot(r.command, r.velocity_estimate_m_per_s, r.z1_m,
                                             r.z2_m_per_s, r.z3, r.saturated, fault),
                    (ref.position_m, ref.velocity_m_per_s, ref.acceleration_m_per_s2),
                    (m.position_m, m.p1_pa, m.p2_pa), ctl, chans, drift,
                    acc, p.safe_stop_position_m is not None, node.comm_fault.name,
                    node.state.name, (r.test_state.name, p.test_kind.name, p.test_permitted))


def sample_record(snap: Snapshot) -> dict[str, Any]:
    """Writer process: the JSON object of one sample (schemas.SAMPLE)."""
    ctl, res, ref, meas, ch = snap.control, snap.result, snap.reference, snap.measurement, snap.channels
    test_state, test_kind, permitted = snap.active_test
    fault = {"alarm": False, "detected_class": "NONE", "isolated": "NONE", "size": 0.0,
             "detection_time_s": None, "isolation_time_s": None, "confidence": 0.0,
             "test_state": test_state}
    f = res.fault
    if f is not None:
        fault = {"alarm": bool(f.alarm), "detected_class": f.detected_class,
                 "isolated": f.isolated, "size": fnum(f.size),
                 "detection_time_s": f.detection_time_s, "isolation_time_s": f.isolation_time_s,
                 "confidence": fnum(f.confidence), "test_state": test_state}
    acc = snap.accommodating
    return {
        "t_s": fnum(snap.t_s),
        "reference": {"position_m": fnum(ref[0]), "velocity_m_per_s": fnum(ref[1]),
                      "acceleration_m_per_s2": fnum(ref[2])},
        "measurement": {"position_m": fnum(meas[0]), "p1_pa": fnum(meas[1]),
                        "p2_pa": fnum(meas[2])},
        "velocity_estimate_m_per_s": fnum(res.velocity_estimate_m_per_s),
        "z1_m": fnum(res.z1_m), "z2_m_per_s": fnum(res.z2_m_per_s), "z3": fnum(res.z3),
        "u": fnum(res.command), "u_n": fnum(ctl.u_n), "u_r": fnum(ctl.u_r),
        "saturated": bool(res.saturated),
        "theta": {n: fnum(x) for n, x in zip(THETA_NAMES, ctl.theta, strict=True)},
        "adaptation_held": bool(ctl.adaptation_held),
        "compensation": {"kind": ctl.compensation_kind, "blend": fnum(ctl.compensation_blend),
                         "theta_4f": fnum(ctl.theta_4f)},
        "residuals": {
            "p1": {"residual": fnum(ch[0]), "threshold": fnum(ch[1]), "alarm": bool(ch[2])},
            "p2": {"residual": fnum(ch[3]), "threshold": fnum(ch[4]), "alarm": bool(ch[5])},
            "velocity": {"residual": fnum(ch[6]), "threshold": fnum(ch[7]),
                         "alarm": bool(ch[8])},
        },
        "drift_deviation_m_per_s": (None if snap.drift_deviation_m_per_s is None
                                    else num(snap.drift_deviation_m_per_s)),
        "fault": fault,
        "accommodation": {"state": "SAFE_STOP" if snap.safe_stop else ("ACTIVE" if acc != "NONE"
                                                                       else "OFF"),
                          "accommodating": acc},
        "comm_fault": snap.comm_fault,
        "service_state": snap.service_state,
        "active_test": {"kind": test_kind, "permitted": bool(permitted)},
    }


def active_test_record(t_s: float, report: dict[str, Any]) -> dict[str, Any]:
    """Writer process: one finished active test (schemas.ACTIVE_TEST) from its
    ``TestReport.as_dict()``, logged at service time ``t_s``."""
    out = dict(report)
    for key in ("requested_s", "started_s", "ended_s", "confidence", "motion_m"):
        out[key] = fnum(float(out[key]))
    out["size"] = num(float(out["size"]))
    out["estimates"] = {str(k): num(float(v)) for k, v in dict(out["estimates"]).items()}
    return {"t_s": fnum(t_s), **out}


def _fit(f: "Fit") -> dict[str, Any]:
    return {"theta": [fnum(x) for x in f.theta], "sigma": [num(x) for x in f.sigma],
            "lambda_min": fnum(f.lambda_min), "updated": bool(f.updated), "reason": f.reason}


def bls_record(w: "WindowResult", est: "Estimates") -> dict[str, Any]:
    """Writer process: one batch-LS window with its PE/update state (schemas.BLS)."""
    fits = {f"leak_{h}": _fit(f) for h, f in w.leak.items()}
    fits["chambers"] = _fit(w.chambers)
    fits["force"] = _fit(w.force)
    leak = est.leak.get("I")
    return {
        "t_s": fnum(w.t_s), "best_leak": w.best_leak, "fits": fits,
        "estimates": {"bulk_modulus_pa": fnum(est.bulk_modulus_pa),
                      "flow_gain_factor": fnum(est.flow_gain_factor),
                      "internal_leakage_m3_per_s_pa": None if leak is None else num(leak),
                      "mass_kg": num(est.mass_kg), "accepted_windows": est.accepted_windows},
    }
