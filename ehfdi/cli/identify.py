"""``ehfdi identify``: the model of an axis from healthy logs, written as a partial service
config (docs/commissioning.md, "Identification").

Reads the service's samples of one or more MCAP logs of the same axis (either device
profile; best commissioning runs, ``trajectory: {kind: commissioning}``) and the service
config stored in the first, solves the batch-LS equations of the detector once over all
of them and writes the ``model:`` entries it identified with nominal values and sets
(``--out``) and the noise levels it measured at rest. A CiA 408 log carries the spool's
reading: the valve's natural frequency and damping are identified from it first (and the
pressure equations then use them). Refuses (exit 2, one line) logs that are too short or
do not excite a parameter, naming the parameter and the excitation level.

``--report DIR`` writes report.md (fit quality per equation, confidence per parameter, the
written sets against the config's) and residuals.png.

``--validate OTHER.mcap`` then runs the detectors with the identified config (OTHER's
stored config with the written entries merged in) on a second healthy log and reports
every alarm (exit 1 if there is one) and the residuals' peak against their thresholds.
"""

from __future__ import annotations  # numpy's types in the signatures: imported only to run

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ehfdi.cli.help import HelpFormatter, examples

if TYPE_CHECKING:
    import numpy as np

    from service.commissioning.identify import Identified, Valve
    from service.config import ServiceConfig

#: the decoded CiA 408 frames with the spool's setpoint and its reading
SPOOL_SETPOINT = ("/decoded/CO_RPDO1", "SpoolSetpoint")
SPOOL_ACTUAL = ("/decoded/CO_TPDO1", "SpoolActual")
#: the supply transducer's readings: the DBC profile's frame, the CiA 408 valve's TPDO
SUPPLY_READINGS = (("/decoded/SUPPLY_DATA", "SupplyPressure"),
                   ("/decoded/CO_TPDO3", "SupplyPressure"))


EXAMPLES = examples(
    "ehfdi identify commissioning.mcap --out identified.yaml --report identify-report",
    "ehfdi identify run1.mcap run2.mcap --out identified.yaml --validate run3.mcap",
)


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "identify",
        help="identify the axis' model and uncertainty sets from healthy MCAP logs",
        description=__doc__, epilog=EXAMPLES,
        formatter_class=HelpFormatter,
    )
    p.add_argument("logs", nargs="+", metavar="LOG.mcap",
                   help="healthy service logs of one axis (all used together)")
    p.add_argument("--out", metavar="YAML", required=True,
                   help="the partial service config to write (model: entries, noise levels, "
                   "valve dynamics)")
    p.add_argument("--report", metavar="DIR",
                   help="write report.md and residuals.png into DIR")
    p.add_argument("--validate", metavar="OTHER.mcap",
                   help="then run the detectors with the identified config on this second "
                   "healthy log (open loop, the commands it recorded): its alarms (expected: "
                   "none; exit 1 if any) and the residuals' peak against their thresholds")
    p.set_defaults(func=run)


def _error(msg: str) -> int:
    print(f"ehfdi identify: {msg}", file=sys.stderr)
    return 2


def _samples(data: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    import numpy as np

    def col(f: Any) -> np.ndarray:
        return np.array([f(d) for d in data], dtype=float)

    return {"t_s": col(lambda d: d["t_s"]),
            "position_m": col(lambda d: d["measurement"]["position_m"]),
            "p1_pa": col(lambda d: d["measurement"]["p1_pa"]),
            "p2_pa": col(lambda d: d["measurement"]["p2_pa"]),
            "velocity_m_per_s": col(lambda d: d["velocity_estimate_m_per_s"]),
            "command": col(lambda d: d["u"]),
            "reference_velocity_m_per_s": col(lambda d: d["reference"]["velocity_m_per_s"])}


@dataclasses.dataclass(frozen=True, slots=True)
class _Log:
    path: Path
    cfg: ServiceConfig
    samples: dict[str, np.ndarray]
    #: (setpoint, reading) per SYNC cycle, for a CiA 408 log
    spool: tuple[np.ndarray, np.ndarray] | None


def read_identification_log(path: Path, override: Path | None = None) -> _Log | str:
    """The log's service config (``override`` merged in), its samples and spool readings,
    or why not."""
    import numpy as np

    from service.recording.reader import read_log
    from service.recording.replay import log_config
    from service.recording.schemas import TOPIC_SAMPLE

    if not path.is_file():
        return f"cannot read {path}: no such file"
    log = read_log(path, {TOPIC_SAMPLE, SPOOL_SETPOINT[0], SPOOL_ACTUAL[0],
                          *(t for t, _ in SUPPLY_READINGS)})
    messages = log.messages(TOPIC_SAMPLE)
    if not messages:
        return f"{path} holds no service samples ({TOPIC_SAMPLE})"
    samples = _samples([m.data for m in messages])
    samples["supply_pa"] = _supply(log, np.array([m.log_time_ns for m in messages]))
    return _Log(path, log_config(log, override), samples, _spool(log))


def _supply(log: Any, sample_ns: np.ndarray) -> np.ndarray:
    """Per sample, the latest supply reading at or before it (NaN: none yet, or the log has
    no supply transducer)."""
    import numpy as np

    for topic, field in SUPPLY_READINGS:
        readings = log.messages(topic)
        if readings:
            t = np.array([m.log_time_ns for m in readings])
            p = np.array([m.data[field] for m in readings], dtype=float)
            k = np.searchsorted(t, sample_ns, side="right") - 1
            return np.where(k >= 0, p[np.maximum(k, 0)], np.nan)
    return np.full(sample_ns.size, np.nan)


def _spool(log: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """Per reading, the last setpoint sent at or before it (the fit searches the delay)."""
    import numpy as np

    sent, read = log.messages(SPOOL_SETPOINT[0]), log.messages(SPOOL_ACTUAL[0])
    if not sent or not read:
        return None
    t_sent = np.array([m.log_time_ns for m in sent])
    u = np.array([m.data[SPOOL_SETPOINT[1]] for m in sent], dtype=float)
    t_read = np.array([m.log_time_ns for m in read])
    y = np.array([m.data[SPOOL_ACTUAL[1]] for m in read], dtype=float)
    k = np.searchsorted(t_sent, t_read, side="right") - 1
    return np.where(k >= 0, u[np.maximum(k, 0)], 0.0), y


def _round(x: float) -> float:
    return float(f"{x:.4g}")


@dataclasses.dataclass(frozen=True, slots=True)
class IdentifiedAxis:
    """What ``identify`` made of some logs: the estimates, the valve's dynamics, the
    parameters that keep the config's set (and why), the partial config written, the
    config the logs were identified with."""

    names: str
    cfg: ServiceConfig
    result: Identified
    valve: Valve | str | None
    kept: dict[str, str]
    partial: dict[str, Any]

    def header(self) -> str:
        """The comment lines above the written YAML."""
        r = self.result
        return (f"# identified by ehfdi identify from {self.names}: {r.duration_s:.1f} s, "
                f"{r.samples} samples, {r.rest_s:.1f} s at rest\n"
                "# sets: the estimate +- max(3 sd, 10 %) (docs/commissioning.md)\n"
                + "".join(f"# {k}: {why}: the config's set kept\n" for k, why in self.kept.items())
                + (f"# valve dynamics: {self.valve}: the config's kept\n"
                   if isinstance(self.valve, str) else ""))


def trajectory_part(cfg: ServiceConfig, samples: dict[str, np.ndarray]
                    ) -> dict[str, np.ndarray]:
    """A commissioning run's samples up to its standstill tests (the identification's
    equations hold in motion, not against an end stop); other logs whole."""
    import numpy as np

    from service.commissioning.script import standstill_start_s

    start = standstill_start_s(cfg)
    if start is None:
        return samples
    end = int(np.searchsorted(samples["t_s"], start))
    return {k: v[:end] for k, v in samples.items()}


def identify_samples(cfg: ServiceConfig, samples: list[dict[str, np.ndarray]],
                     names: str) -> Identified | str:
    """:func:`identify` over the runs' samples, or the one-line reason it refused them."""
    from service.commissioning.identify import identify

    try:
        result = identify(cfg, samples)
    except ValueError as exc:
        return f"{names}: {exc}"
    refused = result.refusals()
    if refused:
        return f"{names}: not identifiable: " + "; ".join(refused)
    return result


def identify_logs(paths: list[Path]) -> IdentifiedAxis | str:
    """Identify the axis from ``paths`` (logs of one axis), or the one-line reason why not."""
    from service.commissioning.identify import identify_valve

    logs = []
    for path in paths:
        read = read_identification_log(path)
        if isinstance(read, str):
            return read
        logs.append(read)
    cfg = logs[0].cfg
    period = cfg.runtime.period_s
    for lg in logs[1:]:
        if abs(lg.cfg.runtime.period_s - period) > 1e-12:
            return (f"{lg.path} was sampled every {lg.cfg.runtime.period_s * 1e3:g} ms, "
                    f"{logs[0].path} every {period * 1e3:g} ms: identify one cycle's logs")
    spool_runs = [lg.spool for lg in logs if lg.spool is not None]
    valve: Valve | str | None = identify_valve(period, spool_runs) if spool_runs else None
    if valve is not None and not isinstance(valve, str):  # the pressure equations' spool model
        cfg = dataclasses.replace(cfg, fdi=dataclasses.replace(
            cfg.fdi, regressors=dataclasses.replace(
                cfg.fdi.regressors, valve_omega_rad_per_s=valve.natural_frequency_rad_per_s.value,
                valve_damping=valve.damping_ratio.value)))
    names = ", ".join(lg.path.name for lg in logs)
    result = identify_samples(cfg, [trajectory_part(lg.cfg, lg.samples) for lg in logs], names)
    if isinstance(result, str):
        return result
    kept = result.kept()
    return IdentifiedAxis(names, cfg, result, valve, kept, identified_config(result, valve, kept))


def run(args: argparse.Namespace) -> int:
    import yaml

    axis = identify_logs([Path(name) for name in args.logs])
    if isinstance(axis, str):
        return _error(axis)
    Path(args.out).write_text(axis.header() + yaml.safe_dump(axis.partial, sort_keys=False))
    print_identified(axis.result, axis.valve, axis.kept)
    print(f"written: {args.out}")
    if args.report:
        from ehfdi.cli.identify_report import write_report

        write_report(Path(args.report), axis.names, axis.cfg, axis.result, axis.valve, axis.kept)
        print(f"report: {Path(args.report) / 'report.md'}")
    if args.validate:
        return _validate(Path(args.validate), Path(args.out))
    return 0


def print_identified(result: Identified, valve: Valve | str | None,
                      kept: dict[str, str]) -> None:
    """The identified parameters and the valve's dynamics, one line each."""
    for key, p in result.parameters.items():
        note = f"  {kept[key]}: the config's set kept" if key in kept else ""
        print(f"{key:32s} {p.value:12.4g}  sd {p.sd:10.3g}  excitation {p.lambda_min:.3g} "
              f"(needs {p.pe_min:.3g}){note}")
    if valve is None:
        print("valve dynamics: the logs carry no spool reading (DBC profile): config kept")
    elif isinstance(valve, str):
        print(f"valve dynamics not identified: {valve}: config kept")
    else:
        w, z = valve.natural_frequency_rad_per_s, valve.damping_ratio
        print(f"valve: natural frequency {w.value:.1f} rad/s (sd {w.sd:.2g}), damping "
              f"{z.value:.3f} (sd {z.sd:.2g}), delay {valve.delay_cycles} cycle(s), static "
              f"gain {valve.static_gain:.4f}")


def identified_config(result: Identified, valve: Valve | str | None,
             kept: dict[str, str]) -> dict[str, Any]:
    model: dict[str, Any] = {}
    for key, p in result.parameters.items():
        if p.written and key not in kept:
            lo, hi = p.bounds()
            model[key] = {"nominal": _round(p.value), "min": _round(lo), "max": _round(hi)}
    out: dict[str, Any] = {"model": model}
    realism: dict[str, Any] = {}
    if result.position_noise_std_m is not None and result.pressure_noise_std_pa is not None:
        realism = {"position_noise_std_m": float(f"{result.position_noise_std_m:.3g}"),
                   "pressure_noise_std_pa": float(f"{result.pressure_noise_std_pa:.3g}")}
    if valve is not None and not isinstance(valve, str):
        w, z = valve.natural_frequency_rad_per_s, valve.damping_ratio
        out["fdi"] = {"regressors": {"valve_omega_rad_per_s": _round(w.value),
                                     "valve_damping": _round(z.value)}}
        for p in (w, z):
            lo, hi = p.bounds()
            realism[p.key] = {"nominal": _round(p.value), "min": _round(lo), "max": _round(hi)}
    if realism:
        out["realism"] = realism
    return out


def _validate(path: Path, identified: Path) -> int:
    from service.commissioning.identify import validate

    read = read_identification_log(path, identified)
    if isinstance(read, str):
        return _error(read)
    samples = dict(read.samples)
    samples.pop("supply_pa")  # validation takes the supply as unmeasured (its set)
    v = validate(read.cfg, **samples)
    print(f"validation on {path.name} ({v.duration_s:.1f} s) with {identified}: residual peak / "
          f"threshold P1 {v.peak_ratio[0]:.2f}, P2 {v.peak_ratio[1]:.2f}; "
          + (f"{len(v.alarms)} alarm(s): " + ", ".join(f"{c} / {f} at {t:.3f} s"
                                                        for t, c, f in v.alarms)
             if v.alarms else "no alarm"))
    return 1 if v.alarms else 0
