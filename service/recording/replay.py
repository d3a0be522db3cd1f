"""Replay a log into a fresh service node, offline, as fast as possible (docs/recording.md).

The recorder logs every call of the node in order: each received frame (one ``handle``
call, ``/can/rx``) and each supervision tick (``/service/tick``), both with the exact
clock value the runtime passed and a call number. Replay makes the same calls on a new
:class:`ServiceNode` built from the log's own config and DBC (or an override) and compares
what it produces with the log:

- the frames the node produced (``/can/tx``, per call, byte for byte), and
- the decisions (``/service/events``: detection, isolation, clear, accommodation, safe
  stop), with their service times.

With the same code and config the replay matches exactly; with another config the
differences are the tuning information (:class:`ReplayResult`).
"""

import dataclasses
import gc
import time
from dataclasses import dataclass, field
from itertools import repeat
from operator import itemgetter
from pathlib import Path
from typing import Any

import cantools
import yaml

from dbc.codec import Codec, ValveCommand
from service.config import ServiceConfig
from service.config_io import ConfigError, from_mapping, load_yaml
from service.node import Frame, ServiceNode
from service.pipeline import Pipeline
from service.recording import schemas as S
from service.recording.reader import Log, read_log
from service.recording.session import CONFIG_ATTACHMENT, DBC_ATTACHMENT, software_version
from service.recording.snapshot import EventTracker

DECISIONS = ("detection", "isolation", "cleared", "accommodation_on", "accommodation_off",
             "safe_stop")


@dataclass
class ReplayResult:
    match: bool
    frames_match: bool
    decisions_match: bool
    frames: int                       # received frames replayed
    calls: int
    realtime_factor: float
    recovered_fraction: float
    log_complete: bool
    logged_dropped: int
    outputs_compared: int
    outputs_differing: int
    first_difference: dict[str, Any] | None
    max_command_difference: float
    logged_decisions: list[dict[str, Any]] = field(default_factory=list)
    replayed_decisions: list[dict[str, Any]] = field(default_factory=list)
    logged_version: str = ""
    replay_version: str = ""

    def as_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def deep_merge(base: Any, override: Any) -> Any:
    """``override`` (a partial config mapping) applied onto ``base``."""
    if isinstance(base, dict) and isinstance(override, dict):
        out = dict(base)
        for k, v in override.items():
            out[k] = deep_merge(base.get(k), v) if k in base else v
        return out
    return override


def log_config(log: Log, override: str | Path | None = None) -> ServiceConfig:
    """The service config stored in the log, with ``override`` (partial YAML) applied."""
    raw = log.attachments.get(CONFIG_ATTACHMENT)
    if raw is None:
        raise ConfigError(str(log.path), CONFIG_ATTACHMENT, "the log has no service config")
    data = yaml.safe_load(raw)
    if override is not None:
        data = deep_merge(data, load_yaml(override))
    return from_mapping(ServiceConfig, data, source=str(override or log.path))


def log_codec(log: Log) -> Codec:
    raw = log.attachments.get(DBC_ATTACHMENT)
    if raw is None:
        return Codec()
    return Codec(cantools.database.load_string(raw.decode(), "dbc", strict=True))  # type: ignore[arg-type]


def _calls(log: Log) -> list[tuple[int, str, Any]]:
    """(call, "rx"|"tick", payload) in call order (call numbers are unique)."""
    calls: list[tuple[int, str, Any]] = [(m.data["call"], "rx", m.data)
                                         for m in log.messages(S.TOPIC_RX)]
    for m in log.messages(S.TOPIC_TICK):
        numbers, clocks = m.data["calls"], m.data["clock_s"]
        if len(numbers) != len(clocks):
            raise ValueError(f"a {S.TOPIC_TICK} message has {len(numbers)} calls but "
                             f"{len(clocks)} clock values")
        calls.extend(zip(numbers, repeat("tick"), clocks))
    calls.sort(key=itemgetter(0))
    return calls


def _logged_outputs(log: Log) -> dict[int, list[Frame]]:
    out: dict[int, list[Frame]] = {}
    for m in log.messages(S.TOPIC_TX):
        out.setdefault(m.data["call"], []).append((m.data["id"], bytes(m.data["data"])))
    return out


def _decisions(events: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{"kind": e["kind"], "detail": e["detail"], "t_s": round(e["t_s"], 6)}
            for e in events if e["kind"] in DECISIONS]


def _command(codec: Codec, frame: Frame) -> float | None:
    """The valve command of a VALVE_CMD frame, else None."""
    msg = codec.decode(*frame)
    return msg.spool_setpoint if isinstance(msg, ValveCommand) else None


def replay(path: str | Path, config: str | Path | None = None,
           out: str | Path | None = None) -> ReplayResult:
    """Replay ``path``; ``config``: partial YAML applied onto the log's config; ``out``:
    record the replayed run to this MCAP file."""
    log = read_log(path, {S.TOPIC_RX, S.TOPIC_TX, S.TOPIC_TICK, S.TOPIC_EVENTS,
                          S.TOPIC_RECORDER})
    # the log's messages live until the end and are never garbage: frozen, the collector's
    # full scans leave them out (they took ~15 % of a replay)
    gc.freeze()
    try:
        return _replay(log, path, config, out)
    finally:
        gc.unfreeze()


def _replay(log: Log, path: str | Path, config: str | Path | None,
            out: str | Path | None) -> ReplayResult:
    cfg = log_config(log, config)
    codec = log_codec(log)
    node = ServiceNode(Pipeline(cfg), cfg, codec)
    recorder = None
    if out is not None:
        from service.recording.session import open_recorder

        recorder = open_recorder(out, cfg, codec, extra={
            **log.metadata.get("ehfdi", {}), "replayed_from": str(path)})
    tracker = EventTracker()
    logged = _logged_outputs(log)
    calls = _calls(log)
    cut = None
    if not log.recovery.complete and calls:
        # a truncated log: every call up to the last one whose input, tick batch and output
        # all survived is compared (ticks are logged in batches of 100)
        ticks = [c for m in log.messages(S.TOPIC_TICK) for c in m.data["calls"]]
        rx = [m.data["call"] for m in log.messages(S.TOPIC_RX)]
        cut = min(max(ticks, default=0), max(rx, default=0), max(logged, default=0))
        calls = [c for c in calls if c[0] <= cut]
        logged = {c: f for c, f in logged.items() if c <= cut}
    produced: dict[int, list[Frame]] = {}
    events: list[dict[str, Any]] = []
    frames = 0
    t0 = time.perf_counter()
    for call, kind, payload in calls:
        if kind == "rx":
            frames += 1
            t = payload["clock_s"]
            data = bytes(payload["data"])
            if recorder is not None:
                recorder.rx(t, payload["id"], data, payload["extended"], payload["remote"],
                            payload["error"])
            samples = node.samples
            res = node.handle(t, payload["id"], data, is_extended=payload["extended"],
                              is_remote=payload["remote"], is_error=payload["error"])
            if node.samples != samples:
                events += [{"t_s": node.t_s, "kind": k, "detail": d}
                           for k, d, _ in tracker.update(node)]
                if recorder is not None:
                    recorder.sample(t, node)
        else:
            t = payload
            res = node.tick(t)
            tracker.update_comm(node)
            if recorder is not None:
                recorder.tick(t, node)
        if res:
            produced[call] = res
            if recorder is not None:
                for f in res:
                    recorder.tx(t, *f)
    t_cut = node.t_s
    if calls and cut is None:  # the runtime's shutdown frames go with the last call
        last = calls[-1][0]
        finals = node.final_frames()
        if last in logged and len(logged[last]) > len(produced.get(last, [])):
            produced[last] = produced.get(last, []) + finals
    wall = time.perf_counter() - t0
    if recorder is not None:
        recorder.close()
    compared = differing = 0
    first: dict[str, Any] | None = None
    max_du = 0.0
    for call in sorted(set(logged) | set(produced)):
        a, b = logged.get(call, []), produced.get(call, [])
        for i in range(max(len(a), len(b))):
            fa = a[i] if i < len(a) else None
            fb = b[i] if i < len(b) else None
            compared += 1
            if fa == fb:
                continue
            differing += 1
            if first is None:
                first = {"call": call, "logged": _hex(fa), "replayed": _hex(fb)}
            if fa is not None and fb is not None:
                ua, ub = _command(codec, fa), _command(codec, fb)
                if ua is not None and ub is not None:
                    max_du = max(max_du, abs(ua - ub))
    logged_ev = _decisions([m.data for m in log.messages(S.TOPIC_EVENTS)])
    replayed_ev = _decisions(events)
    if cut is not None:  # decisions up to the service time of the last compared call
        logged_ev = [e for e in logged_ev if e["t_s"] <= t_cut]
        replayed_ev = [e for e in replayed_ev if e["t_s"] <= t_cut]
    stats = log.messages(S.TOPIC_RECORDER)
    dropped = stats[-1].data["dropped"] if stats else 0
    span = _clock(calls[-1]) - _clock(calls[0]) if calls else 0.0
    return ReplayResult(
        match=differing == 0 and logged_ev == replayed_ev,
        frames_match=differing == 0, decisions_match=logged_ev == replayed_ev,
        frames=frames, calls=len(calls),
        realtime_factor=span / wall if wall > 0 else 0.0,
        recovered_fraction=log.recovery.fraction, log_complete=log.recovery.complete,
        logged_dropped=dropped, outputs_compared=compared, outputs_differing=differing,
        first_difference=first, max_command_difference=max_du,
        logged_decisions=logged_ev, replayed_decisions=replayed_ev,
        logged_version=log.metadata.get("ehfdi", {}).get("software_version", ""),
        replay_version=software_version())


def _clock(call: tuple[int, str, Any]) -> float:
    return float(call[2]["clock_s"] if call[1] == "rx" else call[2])


def _hex(f: Frame | None) -> str | None:
    return None if f is None else f"0x{f[0]:03X}#{f[1].hex().upper()}"
