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
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from itertools import chain
from pathlib import Path
from typing import Any

import yaml

from dbc.codec import Codec
from dbc.config_io import ConfigError, from_mapping, load_yaml, move_section_keys
from dbc.frame import ReceivedFrame
from dbc.messages import ValveCommand
from service.config import ServiceConfig
from service.dbc_device import DbcDevice
from service.device import DevicePort, Frame
from service.driver import ServiceDriver
from service.events import DECISIONS
from service.node import ServiceNode
from service.pipeline import Pipeline
from service.recording import schemas
from service.recording.reader import Log, LogMessage, LogStream
from service.recording.session import (
    CONFIG_ATTACHMENT,
    DBC_ATTACHMENT,
    LogExtension,
    software_version,
)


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


#: config keys of earlier versions that no longer mean anything, per section: a log that
#: has them replays without them (the 2 s drift window gave way to the observer bank)
RETIRED_KEYS = {"fdi": ("drift_window_s", "drift_rate_window_s")}


#: keys a log of an earlier version does not have, per section, with what their absence
#: meant then (the shipped default has changed since): no active tests, the seed's
#: accommodation on any isolation
EARLIER_MEANING: dict[str, dict[str, Any]] = {
    "fdi": {"active_tests": "never"}, "accommodation": {"confirmed_only": False}}


def log_config(log: Log, override: str | Path | None = None) -> ServiceConfig:
    """The service config stored in the log (keys retired since dropped), with
    ``override`` (partial YAML) applied."""
    raw = log.attachments.get(CONFIG_ATTACHMENT)
    if raw is None:
        raise ConfigError(str(log.path), CONFIG_ATTACHMENT, "the log has no service config")
    data = yaml.safe_load(raw)
    for section, keys in RETIRED_KEYS.items():
        if isinstance(data, dict) and isinstance(data.get(section), dict):
            for key in keys:
                data[section].pop(key, None)
    for section, meanings in EARLIER_MEANING.items():
        if isinstance(data, dict):
            data[section] = {**meanings, **(data.get(section) or {})}
    # each side's flat section keys into their sections first (dbc/config_io.py), so that
    # a flat key of an earlier log and its section's in the override are one key
    data = move_section_keys(ServiceConfig, data, source=str(log.path))
    if override is not None:
        data = deep_merge(data, move_section_keys(ServiceConfig, load_yaml(override),
                                                  source=str(override)))
    return from_mapping(ServiceConfig, data, source=str(override or log.path))


def log_codec(log: Log) -> Codec:
    raw = log.attachments.get(DBC_ATTACHMENT)
    if raw is None:
        return Codec()
    return Codec.from_dbc_text(raw.decode())


def _decisions(events: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{"kind": e["kind"], "detail": e["detail"], "t_s": round(e["t_s"], 6)}
            for e in events if e["kind"] in DECISIONS]


def _discard(_frame: Frame) -> None:
    """Replay sends nothing: what the node produces is compared with the log."""


def _command(codec: Codec, frame: Frame) -> float | None:
    """The valve command of a VALVE_CMD frame, else None."""
    msg = codec.decode(*frame)
    return msg.spool_setpoint if isinstance(msg, ValveCommand) else None


#: the topics replay reads
TOPICS = frozenset({schemas.TOPIC_RX, schemas.TOPIC_TX, schemas.TOPIC_TICK, schemas.TOPIC_EVENTS,
                    schemas.TOPIC_RECORDER})
#: calls waiting for a missing call number beyond this: that record was dropped
_MAX_PENDING = 5000
_COMPARE_EVERY = 256   # calls compared in batches of this many
_RX, _TX = schemas.TOPIC_RX, schemas.TOPIC_TX


class _Comparison:
    """The tally of the frames compared: how many, how many differ, the first difference,
    the largest difference of the valve command."""

    def __init__(self, codec: Codec) -> None:
        self.codec = codec
        self.compared = self.differing = 0
        self.first: dict[str, Any] | None = None
        self.max_du = 0.0

    def frames(self, call: int, a: list[Frame], b: list[Frame]) -> None:
        """Call ``call``'s logged frames ``a`` against its replayed ones ``b``, in order."""
        for i in range(max(len(a), len(b))):
            fa = a[i] if i < len(a) else None
            fb = b[i] if i < len(b) else None
            self.compared += 1
            if fa == fb:
                continue
            self.differing += 1
            if self.first is None:
                self.first = {"call": call, "logged": _hex(fa), "replayed": _hex(fb)}
            if fa is not None and fb is not None:
                ua, ub = _command(self.codec, fa), _command(self.codec, fb)
                if ua is not None and ub is not None:
                    self.max_du = max(self.max_du, abs(ua - ub))


class _Replayer:
    """Makes the logged calls on ``node`` in call order while the log streams in, and
    compares each call's frames with the logged ones as soon as all of them are read.

    In the file, a call's received frame (/can/rx) and its frames sent (/can/tx) come in
    call order (the recorder's queue is first in, first out); ticks come in batches of
    100 after their calls. A call is made once its number is known to be a frame or a
    tick; its frames are compared once a later call's frame has been read. So what is kept
    is a few hundred calls, whatever the length of the log."""

    def __init__(self, node: ServiceNode, codec: Codec, recorder: Any) -> None:
        self.node, self.recorder = node, recorder
        self.comparison = _Comparison(codec)
        # the frames a call produces are compared, not sent
        self.driver = ServiceDriver(node, _discard, recorder)
        self.pending: dict[int, tuple[str, Any]] = {}
        self.logged: dict[int, list[Frame]] = {}
        self.produced: dict[int, list[Frame]] = {}
        self.next_call = 1
        self.max_rx = self.max_tick = self.max_tx = 0   # the highest calls read, by topic
        self.compared_to = 0                   # calls up to here are compared
        self.frames = self.calls = 0
        self.first_clock: float | None = None
        self.last_clock = 0.0
        self.recent_t: deque[tuple[int, float]] = deque(maxlen=_MAX_PENDING)
        self.events: list[dict[str, Any]] = []
        self.logged_events: list[dict[str, Any]] = []
        self.recorder_stats: dict[str, Any] | None = None

    def feed(self, topic: str, data: dict[str, Any]) -> None:
        if topic == _RX:
            call = data["call"]
            self.pending[call] = ("rx", data)
            self.max_rx = max(self.max_rx, call)
            if call == self.next_call:
                self.advance()
        elif topic == _TX:
            call = data["call"]
            self.logged.setdefault(call, []).append((data["id"], bytes(data["data"])))
            self.max_tx = max(self.max_tx, call)
        elif topic == schemas.TOPIC_TICK:
            numbers, clocks = data["calls"], data["clock_s"]
            if len(numbers) != len(clocks):
                raise ValueError(f"a {schemas.TOPIC_TICK} message has {len(numbers)} calls but "
                                 f"{len(clocks)} clock values")
            for c, t in zip(numbers, clocks, strict=True):
                self.pending[c] = ("tick", t)
            if numbers:
                self.max_tick = max(self.max_tick, max(numbers))
            self.advance()
        elif topic == schemas.TOPIC_EVENTS:
            self.logged_events.append(data)
        elif topic == schemas.TOPIC_RECORDER:
            self.recorder_stats = data

    def advance(self, drain: bool = False, limit: int | None = None) -> None:
        """Make every call whose number is known, in order; ``drain``: the log has ended,
        make the rest (skipping numbers never logged), up to call ``limit`` if given."""
        pending = self.pending
        while pending and (limit is None or self.next_call <= limit):
            item = pending.pop(self.next_call, None)
            if item is None:
                if not drain and len(pending) < _MAX_PENDING:
                    break
                self.next_call = min(pending)  # a dropped record: go on after it
                continue
            self._call(self.next_call, *item)
            self.next_call += 1
        # the frames of a call are all read once a later call's frame has been
        upto = min(max(self.max_rx, self.max_tx), self.next_call) - 1
        if upto - self.compared_to >= _COMPARE_EVERY and not drain:
            self.compare(upto)

    def _call(self, call: int, kind: str, payload: Any) -> None:
        node = self.node
        if kind == "rx":
            self.frames += 1
            t = payload["clock_s"]
            samples = node.samples
            res = self.driver.receive(ReceivedFrame(
                t, payload["id"], bytes(payload["data"]), payload["extended"],
                payload["remote"], payload["error"]))
            if node.samples != samples:
                self.events += [{"t_s": node.t_s, "kind": str(e.kind), "detail": e.detail}
                                for e in node.events if e.kind in DECISIONS]
        else:
            t = payload
            res = self.driver.tick(t)
        if res:
            self.produced[call] = res
        self.calls += 1
        if self.first_clock is None:
            self.first_clock = t
        self.last_clock = t
        self.recent_t.append((call, node.t_s))

    def compare(self, upto: int) -> None:
        """Compare the frames of the calls up to ``upto`` and forget them."""
        if upto <= self.compared_to:
            return
        logged, produced = self.logged, self.produced
        keys = [c for c in set(logged) | set(produced) if c <= upto]
        for call in sorted(keys):
            self.comparison.frames(call, logged.pop(call, []), produced.pop(call, []))
        self.compared_to = upto

    def finish(self, complete: bool) -> float | None:
        """The log has ended: make and compare what is left. Returns the service time up
        to which decisions compare (None: all of them)."""
        if complete:
            self.advance(drain=True)
            last = self.next_call - 1  # the runtime's shutdown frames go with the last call
            if last in self.logged and len(self.logged[last]) > len(self.produced.get(last, [])):
                self.produced[last] = self.produced.get(last, []) + self.node.final_frames()
            self.compare(max([self.compared_to, *self.logged, *self.produced]))
            return None
        # cut short: every call up to the last one whose input, tick batch and output all
        # survived is compared (ticks are logged in batches of 100)
        cut = min(self.max_tick, self.max_rx, self.max_tx)
        self.advance(drain=True, limit=cut)
        self.logged = {c: f for c, f in self.logged.items() if c <= cut}
        self.produced = {c: f for c, f in self.produced.items() if c <= cut}
        self.compare(cut)
        t_cut = self.node.t_s
        for call, t_s in self.recent_t:
            if call <= cut:
                t_cut = t_s
        return t_cut


ReplayDevice = Callable[[ServiceConfig, Codec, Log], "tuple[DevicePort, LogExtension | None]"]
"""A device profile's port rebuilt from a log (its config, DBC and attachments), and what
its recording of the replayed run adds (None: nothing)."""


def dbc_replay_device(cfg: ServiceConfig, codec: Codec, log: Log
                      ) -> "tuple[DevicePort, LogExtension | None]":
    """The DBC profile's port: nothing in the log beyond the config and the DBC."""
    return DbcDevice(codec, cfg.runtime), None


def replay(path: str | Path, config: str | Path | None = None,
           out: str | Path | None = None,
           progress: Callable[[float, float], None] | None = None, *,
           device_for: Callable[[str], ReplayDevice] | None = None) -> ReplayResult:
    """Replay ``path``; ``config``: partial YAML applied onto the log's config; ``out``:
    record the replayed run to this MCAP file; ``progress(fraction of the file read,
    service time [s])`` is called about twice a second. ``device_for(profile name)``: how
    the log's device profile rebuilds its port (the composition root's profile registry,
    ``ehfdi.profiles.replay``); None: the DBC profile's."""
    stream = LogStream(path, set(TOPICS))
    messages = iter(stream)
    first = next(messages, None)  # an ehfdi log has its config and DBC before any message
    if first is not None:
        messages = chain([first], messages)
    log = stream.log
    cfg = log_config(log, config)
    codec = log_codec(log)
    make_device = device_for(cfg.device.profile) if device_for is not None else dbc_replay_device
    device, extension = make_device(cfg, codec, log)
    node = ServiceNode(Pipeline(cfg), cfg, codec, device)
    recorder = None
    if out is not None:
        from service.recording.session import open_recorder

        recorder = open_recorder(out, cfg, codec, extra={
            **log.metadata.get("ehfdi", {}), "replayed_from": str(path)}, lossless=True,
            extension=extension)
    r = _Replayer(node, codec, recorder)
    # what exists now lives on (the node, the config, the caller's objects): frozen, the
    # collector's scans during the replay leave it out
    gc.freeze()
    try:
        return _run(r, stream, messages, recorder, progress)
    finally:
        gc.unfreeze()


def _run(r: _Replayer, stream: LogStream, messages: Iterator[tuple[str, LogMessage]],
         recorder: Any, progress: Callable[[float, float], None] | None) -> ReplayResult:
    log, node = stream.log, r.node
    t0 = time.perf_counter()
    next_report = t0 + 0.5
    for n, (topic, m) in enumerate(messages):
        r.feed(topic, m.data)
        if progress is not None and not n % 2000 and time.perf_counter() >= next_report:
            progress(stream.position / max(stream.total, 1), node.t_s)
            next_report = time.perf_counter() + 0.5
    t_cut = r.finish(log.recovery.complete)
    wall = time.perf_counter() - t0
    if recorder is not None:
        recorder.close()
    logged_ev = _decisions(r.logged_events)
    replayed_ev = _decisions(r.events)
    if t_cut is not None:  # decisions up to the service time of the last compared call
        logged_ev = [e for e in logged_ev if e["t_s"] <= t_cut]
        replayed_ev = [e for e in replayed_ev if e["t_s"] <= t_cut]
    dropped = r.recorder_stats["dropped"] if r.recorder_stats else 0
    span = r.last_clock - r.first_clock if r.first_clock is not None else 0.0
    c = r.comparison
    return ReplayResult(
        match=c.differing == 0 and logged_ev == replayed_ev,
        frames_match=c.differing == 0, decisions_match=logged_ev == replayed_ev,
        frames=r.frames, calls=r.calls,
        realtime_factor=span / wall if wall > 0 else 0.0,
        recovered_fraction=log.recovery.fraction, log_complete=log.recovery.complete,
        logged_dropped=dropped, outputs_compared=c.compared, outputs_differing=c.differing,
        first_difference=c.first, max_command_difference=c.max_du,
        logged_decisions=logged_ev, replayed_decisions=replayed_ev,
        logged_version=log.metadata.get("ehfdi", {}).get("software_version", ""),
        replay_version=software_version())


def _hex(f: Frame | None) -> str | None:
    return None if f is None else f"0x{f[0]:03X}#{f[1].hex().upper()}"
