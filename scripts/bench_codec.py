"""Micro-benchmark of the ehfdi codec: median time per call [us] of each message's
encode, decode and receive (decode + counter check), plus the CRC and cantools
references. Uses timeit (autorange, 7 repeats, median).

Usage: ``python scripts/bench_codec.py [--repeat N]``. Prints a table and, as the last
line, one JSON object ``{"unit": "us", "messages": {NAME: {"encode": ..., "decode": ...,
"receive": ...}}, "reference": {...}}``; the figures go to ``results/codec.json``
(``--result NAME``, ``--no-result``; ehfdi/results.py).
"""

import argparse
import dataclasses
import itertools
import json
import statistics
import sys
import timeit
from collections.abc import Callable

from cantools.autosar.end_to_end import compute_profile2_crc

from dbc.codec import Codec
from dbc.e2e import crc8_autosar_profile2
from dbc.messages import (
    MESSAGE_NAMES,
    AccommodationState,
    CommFault,
    ControllerKind,
    ControlWord,
    DetectedClass,
    FaultEstimate,
    FaultInject,
    FaultInjectAck,
    FaultKind,
    FaultReaction,
    FaultStatus,
    InjectAction,
    InjectResult,
    IsolatedFault,
    Message,
    NodeState,
    NodeStatus,
    RejectCounts,
    Rejected,
    SensorData,
    ServiceState,
    ServiceStatus,
    ValveCommand,
)
from dbc.receiver import Receiver
from ehfdi.results import Figure, add_result_options, result_name, write_result

SOURCES = ["dbc/codec.py", "dbc/e2e.py", "dbc/receiver.py", "dbc/signals.py", "dbc/fast_path.py",
           "dbc/frame.py", "dbc/messages.py", "dbc/database.py", "dbc/ehfdi.dbc"]

SAMPLES: tuple[Message, ...] = (
    SensorData(0, NodeState.ACTIVE, 0.012345, 3.5e6, 1.2e6),
    ValveCommand(0, 0, ControlWord.ACTIVE, -0.25),
    NodeStatus(0, NodeState.ACTIVE, FaultReaction.NONE, True, True, RejectCounts(1)),
    ServiceStatus(0, ServiceState.RUNNING, CommFault.OK, ControllerKind.ARC,
                    RejectCounts()),
    FaultStatus(0, DetectedClass.LEAKAGE, IsolatedFault.INTERNAL_LEAKAGE,
                  AccommodationState.ACTIVE, True, 12.345),
    FaultEstimate(0, IsolatedFault.INTERNAL_LEAKAGE, 2.5e-13),
    FaultInject(FaultKind.INTERNAL_LEAKAGE, InjectAction.INJECT, 2.0, 3e-13, 1, 0),
    FaultInjectAck(FaultKind.INTERNAL_LEAKAGE, InjectAction.INJECT,
                     InjectResult.ACCEPTED, 1, 2),
)


def median_us(func: Callable[[], object], repeat: int) -> float:
    """Median time of one call of ``func`` [us] over ``repeat`` timeit runs."""
    timer = timeit.Timer(func)
    number, _ = timer.autorange()
    runs = timer.repeat(repeat=repeat, number=number)
    return statistics.median(runs) / number * 1e6


def frames_of(codec: Codec, msg: Message) -> list[tuple[int, bytes]]:
    """16 frames of ``msg`` with consecutive counters (one frame if it has none)."""
    if not hasattr(msg, "counter"):
        return [codec.encode(msg)]
    if isinstance(msg, SensorData | ValveCommand):  # NamedTuples
        return [codec.encode(msg._replace(counter=k)) for k in range(16)]
    return [codec.encode(dataclasses.replace(msg, counter=k)) for k in range(16)]  # type: ignore[arg-type]


def bench_message(codec: Codec, msg: Message, repeat: int) -> dict[str, float]:
    """Encode/decode/receive medians [us] of one message."""
    name = MESSAGE_NAMES[type(msg)]
    arbitration_id, data = codec.encode(msg)
    assert not isinstance(codec.decode(arbitration_id, data), Rejected)
    receiver = Receiver(codec, {name})
    frames = itertools.cycle(frames_of(codec, msg))

    def receive() -> object:
        frame_id, payload = next(frames)
        return receiver.receive(frame_id, payload)

    result = {
        "encode": median_us(lambda: codec.encode(msg), repeat),
        "decode": median_us(lambda: codec.decode(arbitration_id, data), repeat),
        "receive": median_us(receive, repeat),
    }
    assert receiver.counts == RejectCounts(), receiver.counts
    return result


def bench_reference(codec: Codec, repeat: int) -> dict[str, float]:
    """CRC (ours vs cantools) and cantools' own SENSOR_DATA encode/decode [us]."""
    _, data = codec.encode(SAMPLES[0])
    message = codec.database.get_message_by_name("SENSOR_DATA")
    signals = message.decode(data, decode_choices=False)
    assert isinstance(signals, dict)
    return {
        "crc8_profile2": median_us(lambda: crc8_autosar_profile2(data, 0x42), repeat),
        "cantools_profile2_crc": median_us(lambda: compute_profile2_crc(data, 0x42), repeat),
        "cantools_sensor_encode": median_us(lambda: message.encode(signals), repeat),
        "cantools_sensor_decode": median_us(
            lambda: message.decode(data, decode_choices=False), repeat
        ),
    }


def figures(messages: dict[str, dict[str, float]], reference: dict[str, float]) -> list[Figure]:
    """The per-sample messages' times and the CRC's, against cantools' (the rest in data)."""
    out = []
    for name in ("SENSOR_DATA", "VALVE_CMD"):
        for op in ("encode", "decode", "receive"):
            out.append(Figure(f"{name}.{op}", f"{name} {op}, median per call",
                              messages[name][op], "us"))
    out += [
        Figure("crc8_profile2", "E2E profile 2 CRC-8, median per call", reference["crc8_profile2"],
               "us"),
        Figure("cantools_sensor_decode", "cantools' own SENSOR_DATA decode, for comparison",
               reference["cantools_sensor_decode"], "us"),
    ]
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table; the last line is JSON."""
    parser = argparse.ArgumentParser(description="ehfdi codec micro-benchmark")
    parser.add_argument("--repeat", type=int, default=7, help="timeit repeats (median)")
    add_result_options(parser, "codec")
    args = parser.parse_args(argv)
    codec = Codec()
    results = {MESSAGE_NAMES[type(m)]: bench_message(codec, m, args.repeat) for m in SAMPLES}
    reference = bench_reference(codec, args.repeat)
    print(f"{'message':18} {'encode us':>10} {'decode us':>10} {'receive us':>11}")
    for name, r in results.items():
        print(f"{name:18} {r['encode']:>10.2f} {r['decode']:>10.2f} {r['receive']:>11.2f}")
    for name, value in reference.items():
        print(f"{name:30} {value:>8.2f} us")
    rounded = {n: {k: round(v, 3) for k, v in r.items()} for n, r in results.items()}
    reference = {k: round(v, 3) for k, v in reference.items()}
    target = result_name(args)
    if target is not None:
        write_result(target, figures(rounded, reference), script="scripts/bench_codec.py",
                     sources=SOURCES, data={"repeat": args.repeat, "unit": "us",
                                            "messages": rounded, "reference": reference})
    print(json.dumps({"unit": "us", "messages": rounded, "reference": reference}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
