"""``ehfdi inject``: send a FAULT_INJECT frame to the simulated node and wait for its ack.

Exit codes: 0 accepted, 1 no acknowledgement within --timeout, 3 rejected by the node
(the reason is printed), 2 bad arguments or config.
"""

import argparse
import dataclasses
import sys
import time
from typing import TYPE_CHECKING

from dbc.bus_options import add_bus_arguments
from dbc.messages import FaultInject, FaultInjectAck, FaultKind, InjectAction, InjectResult
from dbc.secoc import FRESHNESS_UNIT_S, KEY_ENV, freshness_value, load_key, mac24
from ehfdi.cli.help import HelpFormatter, examples

if TYPE_CHECKING:
    import can

    from dbc.codec import Codec

EXAMPLES = examples(
    "ehfdi inject L1 -i socketcan -c vcan0              # the catalogue's L1, its size and ramp",
    "ehfdi inject internal_leakage --magnitude 2e-12 --ramp-s 1.5 --node-id 2 -i socketcan -c vcan0",
    "ehfdi inject L1 --clear -i socketcan -c vcan0",
    "ehfdi inject --clear --key-file secoc.key -i socketcan -c vcan0   # every fault, authenticated",
)

def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    kinds = ", ".join(k.name for k in FaultKind)
    p = sub.add_parser(
        "inject",
        allow_abbrev=False,  # "--key HEX" must not pass as --key-file
        help="inject or clear a fault on the simulated node",
        description="Send FAULT_INJECT to the sim node over the bus and wait for "
        "FAULT_INJECT_ACK. FAULT is a catalogue id from config/faults.yaml (L1, C1, S3, ...: "
        "its reference size and ramp are the defaults) or a fault kind (" + kinds + "). "
        "Exit 0 accepted, 1 no ack, 3 rejected by the node.",
        epilog=EXAMPLES, formatter_class=HelpFormatter,
    )
    p.add_argument("fault", nargs="?", help="catalogue id or fault kind (omit with --clear: all)")
    p.add_argument("--magnitude", type=float,
                   help="size in the kind's unit (leakage m^3/(s Pa), bulk modulus Pa, bias Pa, "
                   "drift m/s, valve gain factor)")
    p.add_argument("--ramp-s", type=float, help="ramp time in s (0 = step; 0.5 s steps, max 31.5)")
    p.add_argument("--clear", action="store_true", help="clear this fault (all faults without FAULT)")
    p.add_argument("--node-id", type=int, default=1, metavar="N",
                   help="the axis (its node id, 1-15; default 1): the request goes on its "
                   "FAULT_INJECT id")
    p.add_argument("--timeout", type=float, default=1.0, metavar="S",
                   help="how long to wait for the acknowledgement (default 1 s)")
    p.add_argument("--config", help="sim node YAML whose bus section to use (default config/sim_node.yaml)")
    p.add_argument("--key-file", metavar="PATH",
                   help="hex key for authenticated injection (SecOC-style MAC and freshness; "
                   f"default: ${KEY_ENV} if set, else unauthenticated). The key itself is never "
                   "accepted on the command line")
    add_bus_arguments(p)
    p.set_defaults(func=run)


def build_request(args: argparse.Namespace, freshness: int) -> FaultInject:
    """The request frame's content from the arguments. Raises ConfigError on bad input."""
    from dbc.config_io import ConfigError
    from sim_node.faults import STUCK_KINDS, UNITS, FaultSpec, load_catalogue

    if args.fault is None:
        if not args.clear:
            raise ConfigError("command line", "FAULT", "give a fault id or kind, or --clear")
        return FaultInject(FaultKind.INTERNAL_LEAKAGE, InjectAction.CLEAR_ALL, 0.0, 0.0, freshness, 0)
    catalogue = load_catalogue()
    if args.fault in catalogue:
        entry = catalogue[args.fault]
        kind, magnitude, ramp = entry.kind, entry.magnitude, entry.ramp_s
    elif args.fault.upper() in FaultKind.__members__:
        kind, magnitude, ramp = FaultKind[args.fault.upper()], None, 0.0
    else:
        raise ConfigError("command line", "FAULT", f"unknown fault {args.fault!r} "
                          f"(catalogue: {', '.join(catalogue)}; kinds: {', '.join(FaultKind.__members__)})")
    if args.clear:
        # the multiplexed magnitude signal must be present; it means nothing when clearing
        no_size = None if kind in STUCK_KINDS else 0.0
        return FaultInject(kind, InjectAction.CLEAR, 0.0, no_size, freshness, 0)
    if args.magnitude is not None:
        magnitude = args.magnitude
    if args.ramp_s is not None:
        ramp = args.ramp_s
    if not 0.0 <= ramp <= 31.5:
        raise ConfigError("command line", "--ramp-s", "must be within 0..31.5 s")
    try:
        FaultSpec(kind, magnitude, ramp)
    except ValueError as exc:
        raise ConfigError("command line", "--magnitude", f"{exc} [{UNITS[kind]}]") from None
    return FaultInject(kind, InjectAction.INJECT, ramp, magnitude, freshness, 0)


def _signed(args: argparse.Namespace, codec: "Codec", key: bytes | None,
            fv: int) -> tuple[FaultInject, int, bytes]:
    from dbc.config_io import ConfigError

    request = build_request(args, fv & 0xFF)
    try:
        frame_id, payload = codec.encode(request)
        if key is not None:  # the MAC covers bytes 0..4, the freshness byte among them
            request = dataclasses.replace(request, mac=mac24(key, frame_id, payload, fv))
            frame_id, payload = codec.encode(request)
    except ValueError as exc:
        raise ConfigError("command line", "--magnitude", f"not encodable: {exc}") from None
    return request, frame_id, payload


def run(args: argparse.Namespace) -> int:
    import can

    from dbc.bus import open_bus
    from dbc.codec import Codec
    from dbc.config_io import ConfigError
    from sim_node.config import load_sim_node_config

    cfg, _ = load_sim_node_config(args.config)
    try:
        codec = Codec.for_node(args.node_id)
    except ValueError as exc:
        raise ConfigError("command line", "--node-id", str(exc)) from None
    key = load_key(args.key_file)
    ack_id = codec.frame_id("FAULT_INJECT_ACK")
    with open_bus(cfg.bus, args) as bus:
        deadline = time.monotonic() + args.timeout
        fv = freshness_value()
        for attempt in range(2):
            request, frame_id, payload = _signed(args, codec, key, fv)
            bus.send(can.Message(arbitration_id=frame_id, data=payload, is_extended_id=False))
            ack = _wait_ack(bus, codec, ack_id, request, deadline)
            if ack is None:
                break
            active = [k.name for k in FaultKind if ack.active_faults & (1 << int(k))]
            if ack.result is InjectResult.ACCEPTED:
                print(f"{request.action.name} {request.kind.name} accepted; active faults: "
                      f"{', '.join(active) or 'none'}")
                return 0
            if ack.result is InjectResult.STALE_FRESHNESS and attempt == 0:
                # another request took this freshness value (the clock's 10 ms unit): the
                # next one is fresh
                used = fv
                while (fv := freshness_value()) <= used:
                    time.sleep(FRESHNESS_UNIT_S / 4)
                continue
            print(f"{request.action.name} {request.kind.name} rejected by the node: "
                  f"{ack.result.name}", file=sys.stderr)
            return 3
    print(f"no acknowledgement within {args.timeout:g} s (is the sim node running on this bus?)",
          file=sys.stderr)
    return 1


def _wait_ack(bus: "can.BusABC", codec: "Codec", ack_id: int, request: FaultInject,
              deadline: float) -> FaultInjectAck | None:
    """The node's acknowledgement of ``request`` (same freshness byte), None at the deadline."""
    while (remaining := deadline - time.monotonic()) > 0:
        msg = bus.recv(timeout=remaining)
        if msg is None or msg.arbitration_id != ack_id or msg.is_extended_id:
            continue
        ack = codec.decode(msg.arbitration_id, bytes(msg.data))
        if isinstance(ack, FaultInjectAck) and ack.freshness == request.freshness:
            return ack
    return None
