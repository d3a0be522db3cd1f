"""``ehfdi demo``: a scenario end to end, the sim node and the service in one process on
python-can's virtual bus (the run itself: ``ehfdi/demo.py``): prints tracking figures and
pressure ranges from the simulator's truth, writes the MCAP log and its report."""

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from ehfdi.cli.choices import PROFILE_NAMES
from ehfdi.cli.help import HelpFormatter, examples
from ehfdi.live_option import add_live_argument, live_from

if TYPE_CHECKING:
    from ehfdi.demo import DemoSummary
    from service.config import ServiceConfig

EXAMPLES = examples(
    "ehfdi demo                                  # scenario L1: an internal leakage, accommodated",
    "ehfdi demo --scenario C1 --no-accommodation --out runs/c1-plain --json c1.json",
    "ehfdi demo --scenario healthy --duration 5 --no-record",
    "ehfdi demo --profile cia408 --cycle-ms 2 --axes 3 --fault-axis 2",
    "ehfdi demo --axis-profile axis.yaml --active-tests at_dwell",
)


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser(
        "demo",
        help="run sim node + service in one process and print tracking figures",
        description="Run a scenario end to end on python-can's virtual bus (sim node and "
        "service exchanging DBC frames every 1 ms) and print tracking RMS before and after "
        "the fault, the largest and final tracking error and the chamber pressure ranges.",
        epilog=EXAMPLES, formatter_class=HelpFormatter,
    )
    p.add_argument("--scenario", default="L1",
                   help="scenario name (config/scenarios/NAME.yaml) or YAML path (default L1)")
    p.add_argument("--no-accommodation", action="store_true",
                   help="disable the fault-compensating control (for comparison)")
    p.add_argument("--active-tests", choices=("on_detection", "at_dwell", "never"),
                   help="when to run the active standstill tests (fdi.active_tests; the "
                   "simulated node permits them), acting only on confirmed isolations "
                   "(accommodation.confirmed_only); default: the service config's "
                   "(shipped: on_detection, confirmed only)")
    p.add_argument("--controller", choices=("arc", "pid"),
                   help="position controller of the service (default: the service config's)")
    p.add_argument("--axis-profile", metavar="PROFILE.yaml",
                   help="the axis profile `ehfdi commission` wrote: its model, gains and "
                   "learnt normal behaviour applied over the service config")
    p.add_argument("--config", metavar="YAML",
                   help="service config (default config/service.yaml); the scenario's "
                   "trajectory replaces its trajectory")
    p.add_argument("--realtime", action="store_true", help="real-time pacing instead of lockstep")
    p.add_argument("--profile", choices=PROFILE_NAMES, default="dbc",
                   help="device profile: dbc (our DBC node, default) or cia408 (the simulated "
                   "CiA 408 valve, booted by the service and cycled by its SYNC; lockstep)")
    p.add_argument("--cycle-ms", type=int, metavar="MS",
                   help="with --profile cia408: the SYNC cycle (1, 2, 5 ms...; default the "
                   "config's device.cycle_s); the service samples once per cycle "
                   "(docs/cia408.md, \"Cycle times\")")
    p.add_argument("--duration", type=float, metavar="S", help="override the scenario duration")
    p.add_argument("--json", metavar="PATH", help="also write the summary as JSON")
    p.add_argument("--out", metavar="DIR",
                   help="where the MCAP log and its report go (default: a fresh folder "
                   "runs/<time>-<scenario>)")
    p.add_argument("--no-record", action="store_true",
                   help="do not write the MCAP log and report")
    p.add_argument("--axes", type=int, metavar="N",
                   help="N axes (node ids 1..N) on one bus, one sim node runtime and one "
                   "service runtime for all (cia408: N valves, one SYNC); the scenario's "
                   "faults on --fault-axis only, the others run it healthy; one log per axis "
                   "(axis<N>.mcap); refused if the axes do not fit the bus (cia408 at 1 ms: "
                   "one valve; --cycle-ms 2: three; docs/multi_axis.md)")
    p.add_argument("--fault-axis", type=int, metavar="K",
                   help="with --axes: the node id that gets the scenario's faults (default N)")
    add_live_argument(p)
    p.set_defaults(func=run)


def _mm(x: float | None) -> str:
    return "-" if x is None or math.isnan(x) else f"{x * 1e3:.3f}"


def print_summary(s: "DemoSummary") -> None:
    print(f"scenario {s.scenario}: {s.duration_s:g} s, {s.mode}, controller {s.controller}, "
          f"{s.counts.realtime_factor:.1f}x real time")
    rows = [
        ("tracking RMS 2 s..end [mm]", _mm(s.tracking.tracking_rms_m)),
        ("tracking RMS 2 s..fault [mm]", _mm(s.tracking.tracking_rms_before_fault_m)),
        ("tracking RMS fault..end [mm]", _mm(s.tracking.tracking_rms_after_fault_m)),
        ("tracking max |e| 2 s..end [mm]", _mm(s.tracking.tracking_max_m)),
        ("tracking final |e| [mm]", _mm(s.tracking.tracking_final_m)),
        ("P1 range [MPa]", f"{s.tracking.p1_range_pa[0] / 1e6:.3f} .. {s.tracking.p1_range_pa[1] / 1e6:.3f}"),
        ("P2 range [MPa]", f"{s.tracking.p2_range_pa[0] / 1e6:.3f} .. {s.tracking.p2_range_pa[1] / 1e6:.3f}"),
        ("fault onset [s]", "-" if s.fault_onset_s is None else f"{s.fault_onset_s:g}"),
        ("realtime factor", f"{s.counts.realtime_factor:.2f}x ({s.counts.wall_s:.2f} s wall)"),
        ("node: watchdog trips / rejected frames", f"{s.counts.watchdog_trips} / {s.counts.rejected_frames}"),
        ("service: samples / timeouts / rejected frames",
         f"{s.counts.service_samples} / {s.counts.service_timeouts} / {s.counts.service_rejected_frames}"),
    ]
    if not s.faults:
        rows.append(("fault detected", "none"))
    for f in s.faults:
        truth = "false alarm" if f["id"] is None else f"injected {f['id']} at {f['onset_s']:g} s"
        rows.append((f"fault detected at {f['detected_s']:.3f} s", f"{f['detected_class']}, "
                     f"isolated as {f['isolated_as']} (size {f['size']:.4g}); {truth}"))
    width = max(len(r[0]) for r in rows)
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")
    if s.fault_status_changes:
        print("  fault status changes (service time; events: detected / isolated / accommodation):")
        events = [", ".join(c["events"]) for c in s.fault_status_changes]  # type: ignore[arg-type]
        w = max(map(len, events))
        for c, ev in zip(s.fault_status_changes, events, strict=True):
            print(f"    {c['t_s']:9.3f} s  {ev:<{w}}  {c['detected_class']} / {c['isolated_as']} / "
                  f"{c['accommodation']}")


def run(args: argparse.Namespace) -> int:
    from dbc.config_io import ConfigError
    from ehfdi.axes import numbered_axes
    from ehfdi.demo import run_axes
    from ehfdi.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if args.duration is not None:
        if args.duration <= 0:
            print("ehfdi demo: --duration must be positive", file=sys.stderr)
            return 2
        scenario = dataclasses.replace(scenario, duration_s=args.duration)
    service = _service(args)
    if service is None:
        return 2
    several = args.axes is not None or args.fault_axis is not None
    live = live_from(args, several)
    n = args.axes if args.axes is not None else 1
    fault_axis = args.fault_axis if args.fault_axis is not None else n
    if not 1 <= fault_axis <= n:
        raise ConfigError("command line", "--fault-axis", f"must be one of the node ids 1..{n}")
    cfgs = numbered_axes(service, n) if several else [service]
    healthy = dataclasses.replace(scenario, name=f"{scenario.name}-healthy", faults=())
    scenarios = [scenario if k == fault_axis else healthy for k in range(1, n + 1)]
    out: Path | None = None
    if not args.no_record:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        name = f"{scenario.name}-{n}axes" if several else scenario.name
        out = Path(args.out) if args.out else Path("runs") / f"{stamp}-{name}"
        out.mkdir(parents=True, exist_ok=True)
    if several:
        summaries = run_axes(scenarios, cfgs, realtime=args.realtime, progress=True,
                             record_dir=out)
        return _print_axes(args, summaries, out)
    record = out / f"{scenario.name}.mcap" if out is not None else None
    summary = run_axes(scenarios, cfgs, realtime=args.realtime, progress=True,
                       records=[record], live=live)[0]
    print_summary(summary)
    if out is not None and summary.mcap is not None:
        print(f"MCAP log: {summary.mcap}" + (f" ({summary.counts.recorder_dropped} records dropped)"
                                             if summary.counts.recorder_dropped else ""))
        from service.recording.report import write_report

        rep = write_report([Path(summary.mcap)], out)
        print(f"report: {rep}")
    if args.json:
        Path(args.json).write_text(json.dumps(summary.as_json(), indent=2) + "\n")
        print(f"summary written to {args.json}")
    return 0


def _service(args: argparse.Namespace) -> "ServiceConfig | None":
    """The service config the options ask for (None: refused, the reason printed)."""
    from ehfdi.profiles import PROFILES, get_profile

    service = _config(args)
    if args.no_accommodation:
        service = dataclasses.replace(service, accommodation=dataclasses.replace(
            service.accommodation, enabled=False))
    if args.active_tests is not None:
        service = dataclasses.replace(
            service, fdi=dataclasses.replace(service.fdi, active_tests=args.active_tests),
            accommodation=dataclasses.replace(service.accommodation, confirmed_only=True))
    profile = get_profile(args.profile)
    if args.realtime and not profile.demo_realtime:
        print(f"ehfdi demo: --realtime is not available with --profile {profile.name} (run "
              f"`ehfdi sim-node --profile {profile.name}` and `ehfdi service --profile "
              f"{profile.name}`)", file=sys.stderr)
        return None
    if args.cycle_ms is not None and (not profile.cycle_option or args.cycle_ms < 1):
        print("ehfdi demo: --cycle-ms needs --profile " + " or ".join(
            name for name, p in PROFILES.items() if p.cycle_option) + " and at least 1 ms",
            file=sys.stderr)
        return None
    if args.controller is not None:
        service = dataclasses.replace(service, controller=args.controller)
    service = dataclasses.replace(service, device=dataclasses.replace(
        service.device, profile=args.profile))
    if profile.cycle_option:
        service = profile.at_cycle(service, args.cycle_ms / 1e3 if args.cycle_ms is not None
                                   else service.device.cycle_s)
    return service


def _print_axes(args: argparse.Namespace, summaries: "list[DemoSummary]",
                out: Path | None) -> int:
    for k, s in enumerate(summaries, 1):
        print(f"axis {k} (node id {k}):")
        print_summary(s)
    if out is not None:
        print(f"MCAP logs: {', '.join(str(s.mcap) for s in summaries)}")
    if args.json:
        Path(args.json).write_text(json.dumps([s.as_json() for s in summaries], indent=2) + "\n")
        print(f"summaries written to {args.json}")
    return 0


def _config(args: argparse.Namespace) -> "ServiceConfig":
    """The service config (``--config``) with the axis profile (``--axis-profile``) over it."""
    from ehfdi.axis_profile import load_axis_profile, service_config_with

    profile = load_axis_profile(args.axis_profile) if args.axis_profile else None
    return service_config_with(profile, args.config)
