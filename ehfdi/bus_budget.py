"""Worst-case CAN bus load of the ehfdi contract, from the DBC's GenMsgCycleTime, and the
bus budget of a machine's axes (``ehfdi service --axes``, ``ehfdi demo --axes``).

Classic CAN, standard (11-bit) data frames: ``47 + 8 * DLC`` bits nominal (SOF,
arbitration, control, data, CRC, delimiters, ACK, EOF and the 3-bit intermission) and at
worst ``floor((34 + 8 * DLC - 1) / 4)`` stuff bits on top. A message's load is bits per
frame times frames per second over the bit rate. Event messages (no cycle time) count as
0: they are rare and sporadic. CyclicAndOnChange messages count their cycle only.

With ``--profile cia408 [--cycle-ms N]``: the CANopen frames of one CiA 408 valve as the
service configures it (docs/cia408.md): per SYNC cycle the SYNC (with its counter), RPDO1
and TPDO1/TPDO2 (their sizes from the shipped EDS's mapping), TPDO3 (the supply pressure)
every 10th SYNC, the two heartbeats, plus the service's own messages from the DBC
(SERVICE_STATUS, FAULT_STATUS, FAULT_ESTIMATE, FAULT_CONFIDENCE) and the machine's
MACHINE_STATUS (the DBC profile's node messages are not sent on a CANopen bus).

The budget of several axes (:func:`axes_budget`): per bus (channel), the sum over its axes
of each axis's messages at that axis's configured periods (the control period for
SENSOR_DATA/VALVE_CMD, the status periods for the service's status frames, the DBC's for
the rest; on a CiA 408 bus the SYNC and the service's heartbeat once per bus). A bus whose
worst-case load passes MAX_BUS_LOAD does not fit (docs/multi_axis.md).

``python scripts/bus_load.py [--dbc PATH] [--bitrate BIT_PER_S] [--profile dbc|cia408]
[--cycle-ms N]`` prints one axis's table and, as the last line, one JSON object
``{"total_worst_percent": ..., "total_nominal_percent": ..., "messages": {...}}``.
"""

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from cantools.database.can import Database

from dbc.database import DBC_PATH, load_database
from ehfdi.frame_load import SERVICE_MESSAGES, MessageLoad, frame_bits, frame_load, message_loads
from ehfdi.profiles import PROFILES, get_profile
from ehfdi.results import Figure, write_result
from service.config import ServiceConfig

__all__ = ["MAX_BUS_LOAD", "SERVICE_MESSAGES", "BusBudget", "MessageLoad", "axes_budget",
           "axis_loads", "frame_bits", "frame_load", "message_loads"]

#: the worst-case load a bus may carry: the rest is for error recovery. One error frame
#: (at most 20 bits with its delimiter and intermission) and the retransmission of the
#: longest frame (135 bits) per 1 ms period take 155 bits, 15.5 % of a 1 Mbit/s bus; 20 %
#: leaves that and the jitter of the lowest-priority status frames bounded.
MAX_BUS_LOAD = 0.8


@dataclass(frozen=True, slots=True)
class BusBudget:
    """One bus of a machine: its channel, bit rate, axes (node ids) and worst-case load."""

    channel: str
    bitrate: float
    node_ids: tuple[int, ...]
    worst_load: float
    nominal_load: float

    @property
    def fits(self) -> bool:
        return self.worst_load <= MAX_BUS_LOAD

    def describe(self) -> str:
        return (f"bus {self.channel} at {self.bitrate / 1e6:g} Mbit/s: axes "
                f"{', '.join(map(str, self.node_ids))}, worst-case load "
                f"{self.worst_load:.1%} (nominal {self.nominal_load:.1%}; limit "
                f"{MAX_BUS_LOAD:.0%})")


def axis_loads(cfg: ServiceConfig) -> dict[str, MessageLoad]:
    """One axis's frames at its own configured periods (module doc; its device profile
    lists them)."""
    return get_profile(cfg.device.profile).bus_loads(cfg, float(cfg.bus.bitrate or 1_000_000))


def axes_budget(cfgs: Sequence[ServiceConfig]) -> list[BusBudget]:
    """The budget of every bus the axes ``cfgs`` use (grouped by bus channel)."""
    channels: dict[str, list[ServiceConfig]] = {}
    for cfg in cfgs:
        channels.setdefault(cfg.bus.channel, []).append(cfg)
    out = []
    for channel, group in channels.items():
        worst = nominal = 0.0
        shared_counted: set[str] = set()
        for cfg in group:
            once = get_profile(cfg.device.profile).once_per_bus
            for name, ld in axis_loads(cfg).items():
                if name in once:
                    if name in shared_counted:
                        continue
                    shared_counted.add(name)
                worst += ld.worst_percent / 100.0
                nominal += ld.nominal_percent / 100.0
        out.append(BusBudget(channel, float(group[0].bus.bitrate or 1_000_000),
                             tuple(c.device.node_id for c in group), worst, nominal))
    return out


def default_bitrate(db: Database) -> float:
    """The DBC's Baudrate attribute [bit/s], 1 Mbit/s when absent."""
    attribute = db.dbc.attributes.get("Baudrate") if db.dbc is not None else None
    return float(attribute.value) if attribute is not None else 1e6


def print_table(loads: dict[str, MessageLoad], bitrate: float) -> None:
    """Print the per-message table and the totals."""
    print(f"bus load at {bitrate / 1e6:g} Mbit/s (classic CAN, standard frames)")
    print(f"{'message':18} {'id':>5} {'dlc':>3} {'cycle':>8} {'bits':>4} {'worst':>5}"
          f" {'nominal %':>9} {'worst %':>8}")
    for name, ld in loads.items():
        cycle = f"{ld.cycle_ms:g} ms" if ld.cycle_ms else "event"
        print(f"{name:18} {ld.frame_id:>5} {ld.dlc:>3} {cycle:>8} {ld.bits_nominal:>4}"
              f" {ld.bits_worst:>5} {ld.nominal_percent:>9.3f} {ld.worst_percent:>8.3f}")
    nominal = sum(ld.nominal_percent for ld in loads.values())
    worst = sum(ld.worst_percent for ld in loads.values())
    print(f"{'total':18} {'':>5} {'':>3} {'':>8} {'':>4} {'':>5} {nominal:>9.3f} {worst:>8.3f}")


def result_figures(summary: dict[str, Any], profile: str, cycle_ms: float) -> list[Figure]:
    """The totals as result-file figures (ehfdi/results.py)."""
    where = f"{profile} profile, {summary['bitrate_bit_per_s'] / 1e6:g} Mbit/s" + (
        f", {cycle_ms:g} ms SYNC" if profile == "cia408" else "")
    return [
        Figure("total_worst_percent", f"bus load of one axis, worst case (stuffing) ({where})",
               summary["total_worst_percent"], "%"),
        Figure("total_nominal_percent", f"bus load of one axis, nominal ({where})",
               summary["total_nominal_percent"], "%"),
    ]


def main(argv: list[str] | None = None) -> int:
    """Compute and print the bus load; the last line is JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dbc", type=Path, default=DBC_PATH, help="DBC file")
    parser.add_argument("--bitrate", type=float, default=None, help="bit/s (default: DBC)")
    parser.add_argument("--profile", choices=sorted(PROFILES), default="dbc",
                        help="device profile (default dbc)")
    parser.add_argument("--cycle-ms", type=float, default=1.0,
                        help="cia408: the SYNC period [ms] (default 1)")
    parser.add_argument("--result", metavar="NAME",
                        help="also write the totals to results/NAME.json (ehfdi/results.py)")
    args = parser.parse_args(argv)
    db = load_database(args.dbc)
    bitrate = args.bitrate or default_bitrate(db)
    if args.cycle_ms <= 0:
        parser.error("--cycle-ms must be positive")
    loads = get_profile(args.profile).contract_loads(db, bitrate, args.cycle_ms)
    print_table(loads, bitrate)
    summary = {
        "bitrate_bit_per_s": bitrate,
        "total_worst_percent": round(sum(ld.worst_percent for ld in loads.values()), 4),
        "total_nominal_percent": round(sum(ld.nominal_percent for ld in loads.values()), 4),
        "messages": {name: asdict(ld) for name, ld in loads.items()},
    }
    if args.result:
        write_result(args.result, result_figures(summary, args.profile, args.cycle_ms),
                     script="scripts/bus_load.py", sources=["ehfdi/bus_budget.py",
                                                           "ehfdi/profiles", "dbc/ehfdi.dbc"],
                     data={"profile": args.profile, "cycle_ms": args.cycle_ms, **summary})
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
