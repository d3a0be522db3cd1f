"""``ehfdi identify``: the model of an axis from a healthy log, written as a partial service
config (docs/commissioning.md, "Identification").

Reads the service's samples of one MCAP log (either device profile; best a commissioning
run, ``trajectory: {kind: commissioning}``) and the service config stored in it, solves
the batch-LS equations of the detector once over the whole log and writes the ``model:``
entries it identified with nominal values and sets (``--out``) and the noise levels it
measured at rest. Refuses (exit 2, one line) a log that is too short or does not excite a
parameter, naming the parameter and the excitation level.

``--validate OTHER.mcap`` then runs the detectors with the identified config (OTHER's
stored config with the written entries merged in) on a second healthy log and reports
every alarm (exit 1 if there is one) and the residuals' peak against their thresholds.

Not yet: several logs at once, the valve's bandwidth from a CiA 408 log's spool readings,
external leakages, the report with residual plots.
"""

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

if TYPE_CHECKING:
    from service.config import ServiceConfig


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser(
        "identify",
        help="identify the axis' model and uncertainty sets from a healthy MCAP log",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("log", metavar="LOG.mcap", help="a healthy service log")
    p.add_argument("--out", metavar="YAML", required=True,
                   help="the partial service config to write (model: entries, noise levels)")
    p.add_argument("--validate", metavar="OTHER.mcap",
                   help="then run the detectors with the identified config on this second "
                   "healthy log (open loop, the commands it recorded): its alarms (expected: "
                   "none; exit 1 if any) and the residuals' peak against their thresholds")
    p.set_defaults(func=run)


def _error(msg: str) -> int:
    print(f"ehfdi identify: {msg}", file=sys.stderr)
    return 2


def _samples(data: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    def col(f: Any) -> np.ndarray:
        return np.array([f(d) for d in data], dtype=float)

    return {"t_s": col(lambda d: d["t_s"]),
            "position_m": col(lambda d: d["measurement"]["position_m"]),
            "p1_pa": col(lambda d: d["measurement"]["p1_pa"]),
            "p2_pa": col(lambda d: d["measurement"]["p2_pa"]),
            "velocity_m_per_s": col(lambda d: d["velocity_estimate_m_per_s"]),
            "command": col(lambda d: d["u"]),
            "reference_velocity_m_per_s": col(lambda d: d["reference"]["velocity_m_per_s"])}


def _read(path: Path, override: Path | None = None) -> "tuple[ServiceConfig, dict[str, np.ndarray]] | str":
    """(the log's service config with ``override`` merged in, its samples), or why not."""
    from service.recording.reader import read_log
    from service.recording.replay import log_config
    from service.recording.schemas import TOPIC_SAMPLE

    if not path.is_file():
        return f"cannot read {path}: no such file"
    log = read_log(path, {TOPIC_SAMPLE})
    data = [m.data for m in log.messages(TOPIC_SAMPLE)]
    if not data:
        return f"{path} holds no service samples ({TOPIC_SAMPLE})"
    return log_config(log, override), _samples(data)


def run(args: argparse.Namespace) -> int:
    from service.commissioning import identify

    path = Path(args.log)
    read = _read(path)
    if isinstance(read, str):
        return _error(read)
    cfg, samples = read
    try:
        result = identify(cfg, **samples)
    except ValueError as exc:
        return _error(f"{path}: {exc}")
    refused = result.refusals()
    if refused:
        return _error(f"{path}: not identifiable: " + "; ".join(refused))
    model: dict[str, Any] = {}
    kept = []
    for key, p in result.parameters.items():
        if not p.physical:  # the log did not pin it: the config's set stands
            kept.append(key)
            continue
        lo, hi = p.bounds()
        model[key] = {"nominal": float(f"{p.value:.4g}"), "min": float(f"{lo:.4g}"),
                      "max": float(f"{hi:.4g}")}
    out: dict[str, Any] = {"model": model}
    if result.position_noise_std_m is not None:
        out["realism"] = {"position_noise_std_m": float(f"{result.position_noise_std_m:.3g}"),
                          "pressure_noise_std_pa": float(f"{result.pressure_noise_std_pa:.3g}")}
    header = (f"# identified by ehfdi identify from {path.name}: {result.duration_s:.1f} s, "
              f"{result.samples} samples, {result.rest_s:.1f} s at rest\n"
              "# sets: the estimate +- max(3 sd, 10 %) (docs/commissioning.md)\n"
              + "".join(f"# {k}: estimate not physical, the config's set kept\n" for k in kept))
    Path(args.out).write_text(header + yaml.safe_dump(out, sort_keys=False))
    for key, p in result.parameters.items():
        note = "" if p.physical else "  not physical: the config's set kept"
        print(f"{key:32s} {p.value:12.4g}  sd {p.sd:10.3g}  excitation {p.lambda_min:.3g} "
              f"(needs {p.pe_min:.3g}){note}")
    print(f"written: {args.out}")
    if args.validate:
        return _validate(Path(args.validate), Path(args.out))
    return 0


def _validate(path: Path, identified: Path) -> int:
    from service.commissioning import validate

    read = _read(path, identified)
    if isinstance(read, str):
        return _error(read)
    cfg, samples = read
    v = validate(cfg, **samples)
    print(f"validation on {path.name} ({v.duration_s:.1f} s) with {identified}: residual peak / "
          f"threshold P1 {v.peak_ratio[0]:.2f}, P2 {v.peak_ratio[1]:.2f}; "
          + (f"{len(v.alarms)} alarm(s): " + ", ".join(f"{c} / {f} at {t:.3f} s"
                                                        for t, c, f in v.alarms)
             if v.alarms else "no alarm"))
    return 1 if v.alarms else 0
