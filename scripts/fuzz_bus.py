#!/usr/bin/env python
"""Fuzz both nodes with bad frames while the loop runs; report what was sent and rejected.

The sim node and the service run the healthy scenario frame by frame
(ehfdi/frame_loop.py: real protocol state machines and pipeline, time from the
simulator) while, every period, extra frames reach BOTH nodes:

- random ids (11-bit and 29-bit), random lengths 0..8, random payloads;
- every id of the DBC with random payloads and lengths (CRC, length, range, mux errors);
- E2E-valid SENSOR_DATA / VALVE_CMD / NODE_STATUS frames (correct CRC) with random
  counters (jumps, repeats) and values from all over their ranges, out-of-range raw
  counts, and copies of real frames replayed 1..40 periods later (stale);
- error frames and remote frames;
- bursts (a period with ~50 frames: beyond a 1 Mbit/s bus) and a flood of one id.

The node runs with a FAULT_INJECT key (random FAULT_INJECT payloads are refused as
BAD_MAC and counted; without a key an enabled node would accept the ones that decode).

Checked, for the whole run: no exception escapes either node (each call is guarded and
counted), every VALVE_CMD the service sends and every command the node applies is finite
and in [-1, 1]. Printed: frames sent by kind, rejections by reason on both nodes, the
service's state/communication/fault summary; the last line is JSON. Exit 1 on any crash
or unsafe command.

Usage: ``python scripts/fuzz_bus.py [--frames 100000] [--seed 1]``
"""

import argparse
import collections
import dataclasses
import json
import math
import random
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

from dbc.codec import Codec
from dbc.messages import (
    ControlWord,
    FaultReaction,
    NodeState,
    NodeStatus,
    RejectCounts,
    SensorData,
    ValveCommand,
)
from ehfdi import frame_loop
from ehfdi.scenario import load_scenario
from service.dbc_device import DbcDevice
from service.node import Frame, ServiceNode
from sim_node.node import SimNode

CODEC = Codec()
IDS = sorted(m.frame_id for m in CODEC.database.messages)


class Fuzzer:
    def __init__(self, seed: int, per_period: int) -> None:
        self.rng = random.Random(seed)
        self.per_period = per_period
        self.sent: collections.Counter[str] = collections.Counter()
        self.history: collections.deque[frame_loop.BusFrame] = collections.deque(maxlen=64)

    def _payload(self, n: int) -> bytes:
        return bytes(self.rng.getrandbits(8) for _ in range(n))

    def _valid(self) -> frame_loop.BusFrame:
        r = self.rng
        kind = r.choice(("sensor", "command", "status"))
        if kind == "sensor":
            self.sent["e2e-valid SENSOR_DATA"] += 1
            return CODEC.encode(SensorData(
                r.randrange(16), r.choice(list(NodeState)), r.uniform(-0.12, 0.12),
                r.uniform(0.0, 1.0e7), r.uniform(0.0, 1.0e7)))
        if kind == "command":
            self.sent["e2e-valid VALVE_CMD"] += 1
            return CODEC.encode(ValveCommand(r.randrange(16), r.randrange(16),
                                             r.choice(list(ControlWord)), r.uniform(-1.0, 1.0)))
        self.sent["e2e-valid NODE_STATUS"] += 1
        return CODEC.encode(NodeStatus(r.randrange(16), r.choice(list(NodeState)),
                                       r.choice(list(FaultReaction)), r.random() < 0.5,
                                       r.random() < 0.5, RejectCounts()))

    def one(self) -> frame_loop.BusFrame:
        r = self.rng
        x = r.random()
        if x < 0.25:
            self.sent["random id"] += 1
            if r.random() < 0.2:
                return (r.getrandbits(29), self._payload(r.randint(0, 8)), True, False, False)
            return (r.getrandbits(11), self._payload(r.randint(0, 8)))
        if x < 0.55:
            self.sent["DBC id, random payload"] += 1
            return (r.choice(IDS), self._payload(r.choice((8, 8, 8, 5, r.randint(0, 8)))))
        if x < 0.75:
            return self._valid()
        if x < 0.85 and self.history:
            self.sent["replayed real frame"] += 1
            return r.choice(self.history)
        if x < 0.92:
            self.sent["error frame"] += 1
            return (r.choice(IDS), self._payload(r.randint(0, 8)), False, False, True)
        self.sent["remote frame"] += 1
        return (r.choice(IDS), b"", False, True, False)

    def frames(self, k: int) -> list[frame_loop.BusFrame]:
        r = self.rng
        n = self.per_period
        if k % 500 == 250:
            n = 50  # a burst beyond the bus rate
            self.sent["bursts"] += 1
        out = [self.one() for _ in range(n)]
        if 3000 <= k < 3500:  # a sender flooding one id
            self.sent["flood (0x181, random payload)"] += 5
            out += [(0x181, self._payload(8)) for _ in range(5)]
        r.shuffle(out)
        return out


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description="fuzz both nodes on a running loop")
    ap.add_argument("--frames", type=int, default=100_000, help="bad frames to send (default 100000)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--per-period", type=int, default=14, help="bad frames per 1 ms period")
    return ap.parse_args(argv)


def guard(cls: type, name: str, crashes: collections.Counter[str]) -> None:
    """Replace ``cls.<name>`` by a wrapper that counts an exception in ``crashes`` (and
    returns no frames) instead of letting it escape."""
    orig = getattr(cls, name)

    def wrapped(self: object, *a: object, **kw: object) -> list[Frame]:
        try:
            out: list[Frame] = orig(self, *a, **kw)
            return out
        except Exception as exc:  # counted and reported
            crashes[f"{cls.__name__}.{name}: {type(exc).__name__}: {exc}"] += 1
            return []
    setattr(cls, name, wrapped)


def guard_node_calls(crashes: collections.Counter[str]) -> None:
    """Every handle call guarded: a crash is counted, not fatal, so the whole run reports."""
    guard(ServiceNode, "handle", crashes)
    guard(ServiceNode, "tick", crashes)
    guard(SimNode, "handle", crashes)


def command_checker(fz: Fuzzer, unsafe: list[float]) -> Callable[[Frame], None]:
    """The hook on every frame the service sends: kept for replay by ``fz``, and the
    setpoint of a VALVE_CMD that is not finite and in [-1, 1] appended to ``unsafe``."""
    cmd_id = CODEC.frame_id("VALVE_CMD")

    def check(frame: Frame) -> None:
        fz.history.append(frame)
        if frame[0] == cmd_id:
            m = CODEC.decode(*frame)
            if isinstance(m, ValveCommand) and not (
                    math.isfinite(m.spool_setpoint) and abs(m.spool_setpoint) <= 1.0):
                unsafe.append(m.spool_setpoint)

    return check


@dataclass(frozen=True, slots=True)
class FuzzRun:
    """One fuzzed run of the loop and the figures reported from it."""

    result: frame_loop.LoopResult
    periods: int
    wall_s: float
    bad_sent: int
    applied_bad: list[float]  # commands the node applied that are not finite and in [-1, 1]
    svc_reasons: dict[str, int]
    node_reasons: dict[str, int]


def run_fuzzed_loop(fz: Fuzzer, periods: int, seed: int, check: Callable[[Frame], None]) -> FuzzRun:
    """The healthy scenario for ``periods`` with ``fz``'s frames injected every period."""
    sc = dataclasses.replace(load_scenario("healthy"), duration_s=periods * 1e-3)
    t0 = time.perf_counter()
    sent_before = sum(fz.sent.values())
    # the node has an injection key (as it should wherever the bus is shared): random
    # FAULT_INJECT payloads are refused instead of injecting faults into the plant
    r = frame_loop.run_frame_loop(sc, inject=fz.frames, on_service_frame=check,
                                  node_key=random.Random(seed).randbytes(16))
    wall = time.perf_counter() - t0
    bad_sent = sum(fz.sent.values()) - sent_before - fz.sent["bursts"]
    applied_bad = [u for u in r.command if not (math.isfinite(u) and abs(u) <= 1.0)]
    device = r.service.device
    assert isinstance(device, DbcDevice)
    svc_reasons = {k.name: v for k, v in device.receiver.reason_counts.items()}
    node_reasons = {k.name: v for k, v in r.node.receiver.reason_counts.items()}
    return FuzzRun(r, periods, wall, bad_sent, applied_bad, svc_reasons, node_reasons)


def print_report(run: FuzzRun, fz: Fuzzer, seed: int, crashes: collections.Counter[str],
                 unsafe: list[float]) -> None:
    """Frames sent by kind, rejections by reason on both nodes, the nodes' summaries."""
    r, periods = run.result, run.periods
    fault = r.service.last_result.fault if r.service.last_result is not None else None
    print(f"fuzz: {run.bad_sent} bad frames to both nodes over {periods} periods "
          f"({periods / 1000:.1f} s simulated, {run.wall_s:.1f} s wall), seed {seed}")
    for kind, n in sorted(fz.sent.items()):
        print(f"  sent {kind:<32} {n}")
    print("  service rejected by reason: " + ", ".join(f"{k} {v}" for k, v in run.svc_reasons.items()))
    print("  node rejected by reason:    " + ", ".join(f"{k} {v}" for k, v in run.node_reasons.items()))
    print(f"  service: samples {r.service.samples}, timeouts {r.service.timeouts}, "
          f"states seen {sorted(set(r.service_states))}, comm {sorted(set(r.comm_faults))}, "
          f"fault {fault.isolated.name if fault else None} (alarm {fault.alarm if fault else None})")
    print(f"  node: watchdog trips {r.node.watchdog_trips}, injections refused "
          f"{r.node.injections_refused}, faults active {sorted(k.name for k in r.node.sim.faults.active)}")
    print(f"  crashes {sum(crashes.values())}, unsafe commands sent {len(unsafe)}, "
          f"unsafe commands applied {len(run.applied_bad)}")
    for what, n in crashes.most_common(5):
        print(f"    crash x{n}: {what}")


def result_json(run: FuzzRun, fz: Fuzzer, crashes: collections.Counter[str], unsafe: list[float],
                ok: bool) -> dict[str, object]:
    """The JSON object printed last."""
    r = run.result
    return {
        "bad_frames": run.bad_sent, "periods": run.periods, "sent_by_kind": dict(fz.sent),
        "service_rejected": run.svc_reasons, "node_rejected": run.node_reasons,
        "crashes": sum(crashes.values()), "unsafe_commands_sent": len(unsafe),
        "unsafe_commands_applied": len(run.applied_bad), "service_samples": r.service.samples,
        "service_timeouts": r.service.timeouts, "watchdog_trips": r.node.watchdog_trips,
        "injections_refused": r.node.injections_refused, "wall_s": round(run.wall_s, 1), "ok": ok,
    }


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    fz = Fuzzer(args.seed, args.per_period)
    periods = math.ceil(args.frames / args.per_period)
    crashes: collections.Counter[str] = collections.Counter()
    unsafe: list[float] = []
    guard_node_calls(crashes)
    check = command_checker(fz, unsafe)
    run = run_fuzzed_loop(fz, periods, args.seed, check)
    print_report(run, fz, args.seed, crashes, unsafe)
    ok = not crashes and not unsafe and not run.applied_bad
    print(json.dumps(result_json(run, fz, crashes, unsafe, ok)))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
