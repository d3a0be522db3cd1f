"""MCAP recording: schemas, CRCs, replay, crash recovery, python-can interoperability."""

import dataclasses
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import jsonschema
import pytest
from mcap.reader import make_reader
from support import REPO

from dbc.frame import ReceivedFrame
from ehfdi.demo import run_scenario
from ehfdi.scenario import load_scenario
from service.config import load_service_config
from service.recording import schemas
from service.recording.reader import read_log
from service.recording.replay import replay


@pytest.fixture(scope="module")
def s1_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "s1.mcap"
    summary = run_scenario(dataclasses.replace(load_scenario("S1"), duration_s=10.0), record=path)
    assert summary.mcap == str(path) and summary.counts.recorder_dropped == 0
    return path


def _no_nan(text: str) -> object:
    def bad(name: str) -> None:
        raise ValueError(f"{name} in a JSON message")
    return json.loads(text, parse_constant=bad)


@pytest.mark.slow
def test_every_message_validates_against_its_schema_with_crcs_checked(s1_log: Path) -> None:
    counts: dict[str, int] = {}
    validators: dict[int, jsonschema.protocols.Validator] = {}
    with s1_log.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        for schema, channel, message in reader.iter_messages():
            assert schema is not None and schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            if schema.id not in validators:
                js = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(js)
                validators[schema.id] = jsonschema.Draft202012Validator(js)
            validators[schema.id].validate(_no_nan(message.data.decode()))
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        names = {a.name for a in reader.iter_attachments()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert {"service_config.yaml", "ehfdi.dbc"} <= names
    assert meta["ehfdi"]["scenario"] == "S1" and meta["ehfdi"]["software_version"]
    for topic in (schemas.TOPIC_RX, schemas.TOPIC_TX, schemas.TOPIC_TICK, schemas.TOPIC_SAMPLE,
                  schemas.TOPIC_BLS, schemas.TOPIC_EVENTS, schemas.TOPIC_RECORDER,
                  schemas.DECODED_PREFIX + "SENSOR_DATA",
                  schemas.DECODED_PREFIX + "VALVE_CMD", schemas.DECODED_PREFIX + "FAULT_STATUS"):
        assert counts.get(topic, 0) > 0, topic
    assert counts[schemas.TOPIC_SAMPLE] == 10_000  # one per 1 ms sample
    log = read_log(s1_log, {schemas.TOPIC_EVENTS, schemas.TOPIC_SAMPLE})
    kinds = [(m.data["kind"], m.data["detail"]) for m in log.messages(schemas.TOPIC_EVENTS)]
    # the bias isolated, its test run and logged (a bias cannot be confirmed at rest: the
    # shipped confirmed-only policy reports it and does not correct it)
    assert ("isolation", "P1_SENSOR_BIAS") in kinds
    assert ("active_test", "PRESSURE_CONSISTENCY INCONCLUSIVE P1_SENSOR_BIAS") in kinds
    assert counts[schemas.TOPIC_ACTIVE_TEST] > 0
    # timestamps: integer nanoseconds of the injected (simulated) clock
    samples = log.messages(schemas.TOPIC_SAMPLE)
    steps = {b.log_time_ns - a.log_time_ns for a, b in itertools.pairwise(samples)}
    assert all(isinstance(m.log_time_ns, int) for m in samples)
    assert steps <= {999_999, 1_000_000, 1_000_001}  # 1 ms in ns (float clock rounding)


@pytest.mark.slow
def test_replay_with_the_same_config_matches_exactly(s1_log: Path) -> None:
    r = replay(s1_log)
    assert r.match and r.frames_match and r.decisions_match, r.first_difference
    # 10 s: 10 000 SENSOR_DATA, 1 000 SUPPLY_DATA, 200 NODE_STATUS, and the machine's
    # 1 000 MACHINE_STATUS
    assert r.frames == 12_200 and r.outputs_differing == 0 and r.log_complete
    assert [d["kind"] for d in r.replayed_decisions] == ["detection", "isolation", "active_test"]


@pytest.mark.slow
def test_replay_streams_keeping_a_few_hundred_calls(s1_log: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """Replay reads the log as it goes: what it holds at any time (calls waiting for their
    number, frames waiting for comparison) stays bounded, not the length of the log."""
    import service.recording.replay as replay_module

    held: list[int] = []
    feed = replay_module._Replayer.feed

    def counting(self: replay_module._Replayer, topic: str, data: dict[str, object]) -> None:
        feed(self, topic, data)
        held.append(len(self.pending) + len(self.logged) + len(self.produced))

    monkeypatch.setattr(replay_module._Replayer, "feed", counting)
    progress: list[tuple[float, float]] = []
    r = replay(s1_log, progress=lambda f, t: progress.append((f, t)))
    assert r.match and r.calls > 10_000
    assert max(held) < 1000, max(held)
    assert all(0.0 <= f <= 1.0 for f, _ in progress)


@pytest.mark.slow
def test_replay_with_other_thresholds_reports_the_differences(s1_log: Path, tmp_path: Path) -> None:
    override = tmp_path / "override.yaml"
    override.write_text("fdi:\n  jump:\n    jump_threshold_pa: 1.0e6\n")  # the 0.2 MPa step is not a jump now
    out = tmp_path / "replayed.mcap"
    r = replay(s1_log, override, out)
    assert not r.match and not r.decisions_match and r.outputs_differing > 0
    assert r.first_difference is not None and r.max_command_difference > 0.0
    assert ("isolation", "P1_SENSOR_BIAS") not in [(d["kind"], d["detail"]) for d in r.replayed_decisions]
    again = replay(out)  # the replayed run's own log replays exactly
    assert again.match


@pytest.mark.slow
def test_our_reader_reads_what_the_mcap_reader_reads(s1_log: Path) -> None:
    """read_log walks the file itself (a compiled scan of each chunk): every topic's
    messages, times, sequence numbers, data, metadata and attachments as mcap's reader
    gives them."""
    ours = read_log(s1_log)
    assert ours.recovery.complete and ours.recovery.fraction == 1.0 and not ours.recovery.error
    theirs: dict[str, list[tuple[int, int, object]]] = {}
    with s1_log.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        for _schema, channel, m in reader.iter_messages(log_time_order=False):
            theirs.setdefault(channel.topic, []).append((m.log_time, m.sequence,
                                                         json.loads(m.data)))
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    assert {t: len(v) for t, v in ours.topics.items()} == {t: len(v) for t, v in theirs.items()}
    for topic, msgs in theirs.items():
        assert [(m.log_time_ns, m.sequence, m.data) for m in ours.messages(topic)] == msgs, topic
    assert ours.metadata == meta and ours.attachments == attachments
    assert set(ours.schemas) == set(theirs)
    only = read_log(s1_log, {schemas.TOPIC_RX})
    assert set(only.topics) == {schemas.TOPIC_RX}
    assert len(only.messages(schemas.TOPIC_RX)) == len(theirs[schemas.TOPIC_RX])


def test_a_cut_or_corrupt_log_yields_its_complete_chunks(s1_log: Path, tmp_path: Path) -> None:
    full = read_log(s1_log, {schemas.TOPIC_RX})
    rx = [m.sequence for m in full.messages(schemas.TOPIC_RX)]
    data = s1_log.read_bytes()
    cut = tmp_path / "cut.mcap"
    last = -1
    for size in (0, 5, 8, 100, 5_000, len(data) // 3, len(data) // 2, len(data) - 100):
        cut.write_bytes(data[:size])
        log = read_log(cut, {schemas.TOPIC_RX})
        got = [m.sequence for m in log.messages(schemas.TOPIC_RX)]
        assert not log.recovery.complete and log.recovery.error, size
        assert got == rx[:len(got)] and len(got) >= last  # a prefix, growing with the size
        assert 0 <= log.recovery.bytes_read <= size
        last = len(got)
    assert last > 0.9 * len(rx)
    # a flipped byte in the middle of a chunk (its compressed records): reading stops at that
    # chunk (CRC or decompression error), keeping what came before. (A flip elsewhere may
    # hit a record the reader does not need, e.g. a message index: nothing to detect.)
    with s1_log.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    for c in (chunks[len(chunks) // 4], chunks[len(chunks) // 2], chunks[3 * len(chunks) // 4]):
        bad = bytearray(data)
        bad[c.chunk_start_offset + c.chunk_length // 2] ^= 0xFF
        cut.write_bytes(bytes(bad))
        log = read_log(cut, {schemas.TOPIC_RX})
        got = [m.sequence for m in log.messages(schemas.TOPIC_RX)]
        assert not log.recovery.complete and log.recovery.error, c
        assert got == rx[:len(got)] and 0 < len(got) < len(rx), c
        assert log.recovery.bytes_read <= c.chunk_start_offset
    cut.write_bytes(b"not an mcap file at all")
    assert "magic" in read_log(cut).recovery.error


@pytest.mark.slow
def test_sigkill_loses_at_most_the_last_second(tmp_path: Path) -> None:
    out = tmp_path / "run"
    # its own process group, so that the writer process dies with it (a power cut); killing
    # only the service would let the writer finish the file properly
    proc = subprocess.Popen([sys.executable, "-m", "ehfdi.cli.main", "demo", "--realtime",
                             "--scenario", "healthy", "--duration", "60", "--out", str(out)],
                            start_new_session=True,
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=(tmp_path / "err.txt").open("w"))
    log_path = out / "healthy.mcap"
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (log_path.exists()
                                                   and log_path.stat().st_size > 200_000):
            time.sleep(0.1)
        time.sleep(1.5)
        t_kill = time.monotonic()
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    log = read_log(log_path)
    assert not log.recovery.complete and 0.0 < log.recovery.fraction <= 1.0
    rx = log.messages(schemas.TOPIC_RX)
    assert rx, log.recovery
    # the service clock is time.monotonic() in real time: the same clock as ours
    assert rx[-1].log_time_ns / 1e9 >= t_kill - 1.0, (rx[-1].log_time_ns / 1e9, t_kill)
    r = replay(log_path)
    assert not r.log_complete and r.frames > 1000 and 0.9 < r.recovered_fraction <= 1.0
    assert r.frames_match  # everything recovered replays exactly


@pytest.mark.slow
def test_python_can_logger_and_reader_plugins_and_export(s1_log: Path, tmp_path: Path) -> None:
    # can.Logger / can.LogReader find the .mcap plugins through the entry points
    path = tmp_path / "bus.mcap"
    with can.Logger(str(path)) as writer:
        for k in range(50):
            writer.on_message_received(can.Message(timestamp=1.0 + k * 1e-3, arbitration_id=0x181,
                                                   data=bytes([k, 1, 2, 3]), is_extended_id=False))
    back = list(can.LogReader(str(path)))
    assert len(back) == 50 and back[7].data == bytes([7, 1, 2, 3])
    assert math.isclose(back[-1].timestamp, 1.049, abs_tol=1e-9)
    # our own logs play with can.LogReader too; export to Vector and can-utils formats
    frames = list(can.LogReader(str(s1_log)))
    rx = [f for f in frames if f.is_rx]
    from service.recording.canio import export

    for suffix in (".asc", ".blf", ".log"):
        out = tmp_path / f"s1{suffix}"
        n = export(s1_log, out, "rx")
        again = list(can.LogReader(str(out)))
        assert n == 12_200 == len(again) == len(rx)  # (the machine's MACHINE_STATUS among them)
        assert [m.data for m in again[:500]] == [m.data for m in rx[:500]]


@pytest.mark.slow
def test_the_service_consumes_a_python_can_log_through_the_player(s1_log: Path,
                                                                  tmp_path: Path) -> None:
    """can.LogReader + can.MessageSync (what ``python -m can.player`` does) onto a bus
    where a service runtime listens: it answers the logged sensor frames."""
    from dbc.codec import Codec
    from service.dbc_device import DbcDevice
    from service.node import ServiceNode
    from service.pipeline import Pipeline
    from service.recording.canio import export
    from service.runtime import ServiceRuntime

    played = tmp_path / "sensor.log"
    export(s1_log, played, "rx")
    cfg = load_service_config()
    node = ServiceNode(Pipeline(cfg), cfg, Codec(), DbcDevice(Codec(), cfg.runtime))
    channel = f"player-{os.getpid()}"
    with can.Bus(interface="virtual", channel=channel) as sb, \
            can.Bus(interface="virtual", channel=channel) as pb:
        stop = threading.Event()
        srt = ServiceRuntime(sb, node)
        th = threading.Thread(target=srt.run, args=(stop,), daemon=True)
        th.start()
        sensor_frames = 0
        for sent, msg in enumerate(can.MessageSync(can.LogReader(str(played)),
                                                   timestamps=False, gap=0.0)):
            if sent >= 2000:
                break
            pb.send(msg)
            sensor_frames += msg.arbitration_id == 0x181
            time.sleep(0.0005)
        time.sleep(0.2)
        stop.set()
        th.join(timeout=5)
    assert sensor_frames > 1500 and node.samples >= 0.95 * sensor_frames, (node.samples,
                                                                         sensor_frames)


@pytest.mark.slow
def test_a_lossless_recorder_waits_for_the_writer(tmp_path: Path) -> None:
    """Runs in simulated time (lockstep demo, replay --out) have no deadline: their recorder
    waits for room in the queue instead of dropping."""
    from dbc.codec import Codec
    from service.recording.session import open_recorder

    rec = open_recorder(tmp_path / "all.mcap", load_service_config(), Codec(), queue_size=10,
                        lossless=True)
    for k in range(5_000):  # far faster than the writer
        rec.rx(ReceivedFrame(k * 1e-3, 0x181, bytes(8)))
    stats = rec.close()
    assert stats.dropped == 0 and stats.queued == 5_000
    assert len(read_log(tmp_path / "all.mcap", {schemas.TOPIC_RX}).messages(schemas.TOPIC_RX)) == 5_000


def test_the_recorder_sends_from_the_caller_s_thread_and_survives_its_writer(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """No thread of its own (a sender thread has to win the interpreter lock back from
    the busy loop after every pipe write and fell behind a lockstep run); a path that
    cannot be written fails at once; a writer that dies costs the log, not the loop."""
    from dbc.codec import Codec
    from service.recording.recorder import McapRecorder
    from service.recording.session import open_recorder

    with pytest.raises(OSError):
        open_recorder(tmp_path / "no" / "such" / "dir.mcap", load_service_config(), Codec())
    threads = threading.active_count()
    rec = open_recorder(tmp_path / "lost.mcap", load_service_config(), Codec())
    assert threading.active_count() == threads
    for k in range(1_000):
        rec.rx(ReceivedFrame(k * 1e-3, 0x181, bytes(8)))
    os.kill(rec.writer_pid, signal.SIGKILL)
    for k in range(1_000, 200_000):  # more than the pipe holds: the loss is noticed
        rec.rx(ReceivedFrame(k * 1e-3, 0x181, bytes(8)))
    stats = rec.close()  # logs, does not raise
    assert stats.dropped > 0 and stats.queued + stats.dropped == 200_000
    assert any("MCAP writer lost" in r.message for r in caplog.records)
    caplog.clear()
    odd = open_recorder(tmp_path / "odd.mcap", load_service_config(), Codec())
    odd.rx(ReceivedFrame(0.0, 0x181, bytes(8)))
    odd.event(0.0, 0.0, "odd", detail=lambda: None)  # type: ignore[arg-type]  # no pickle
    for k in range(1, 100):
        odd.rx(ReceivedFrame(k * 1e-3, 0x181, bytes(8)))
    stats = odd.close()  # the batch with it is dropped and counted; the rest is written
    assert stats.dropped == 64 and stats.queued == 36 and stats.written > 0
    assert any("not picklable" in r.message for r in caplog.records)
    assert len(read_log(tmp_path / "odd.mcap", {schemas.TOPIC_RX}).messages(schemas.TOPIC_RX)) == 36
    caplog.clear()
    with pytest.raises(OSError, match="could not start"):  # live: waits for the start-up
        McapRecorder(tmp_path / "bad.mcap", dbc_text="not a DBC", metadata={})
    bad = McapRecorder(tmp_path / "bad.mcap", dbc_text="not a DBC", metadata={}, lossless=True)
    for k in range(200_000):  # simulated time does not wait: the reason is logged
        bad.rx(ReceivedFrame(k * 1e-3, 0x181, bytes(8)))
    assert bad.close().dropped > 0
    assert any("MCAP writer lost: could not start:" in r.message for r in caplog.records)


@pytest.mark.slow
def test_a_full_queue_drops_and_counts_instead_of_blocking(tmp_path: Path) -> None:
    from dbc.codec import Codec
    from service.recording.session import open_recorder

    cfg = load_service_config()
    rec = open_recorder(tmp_path / "small.mcap", cfg, Codec(), queue_size=10)
    for k in range(20_000):  # far faster than the writer: the queue overflows
        rec.rx(ReceivedFrame(k * 1e-3, 0x181, bytes(8)))
    rec.event(20.0, 20.0, "stop", "end of test")
    stats = rec.close()
    assert stats.dropped > 0 and stats.queued + stats.dropped == 20_000
    log = read_log(tmp_path / "small.mcap")
    assert log.recovery.complete
    assert len(log.messages(schemas.TOPIC_RX)) == stats.queued
    assert [m.data["kind"] for m in log.messages(schemas.TOPIC_EVENTS)] == ["stop"]  # never dropped
    last = log.messages(schemas.TOPIC_RECORDER)[-1].data
    assert last["dropped"] == stats.dropped
    # replay streams the log in call order: the dropped calls are gaps it steps over, to
    # the end (it must neither stall at the first gap nor hold the rest in memory)
    r = replay(tmp_path / "small.mcap")
    assert r.log_complete and r.frames == stats.queued and r.calls == stats.queued
    assert r.logged_dropped == stats.dropped


@pytest.mark.slow
def test_a_recorder_and_replay_out_keep_the_codec_s_own_dbc(tmp_path: Path) -> None:
    """open_recorder attaches the DBC of the codec it is given, not the repository's: a log
    made with another DBC, replayed with --out, records that DBC again."""
    from dbc.codec import Codec
    from dbc.database import DBC_PATH
    from dbc.messages import NodeState, SensorData
    from service.recording.session import DBC_ATTACHMENT, open_recorder

    other = DBC_PATH.read_text().replace('VERSION "ehfdi-1"', 'VERSION "ehfdi-1-site-b"', 1)
    assert other != DBC_PATH.read_text()
    codec = Codec.from_dbc_text(other)
    rec = open_recorder(tmp_path / "b.mcap", load_service_config(), codec, lossless=True)
    for k in range(200):
        frame = codec.encode(SensorData(k % 16, NodeState.ACTIVE, 0.0, 2.0e6, 3.3e6))
        rec.rx(ReceivedFrame(k * 1e-3, *frame))
    rec.close()
    assert read_log(tmp_path / "b.mcap").attachments[DBC_ATTACHMENT].decode() == other
    replay(tmp_path / "b.mcap", out=tmp_path / "b2.mcap")
    assert read_log(tmp_path / "b2.mcap").attachments[DBC_ATTACHMENT].decode() == other
