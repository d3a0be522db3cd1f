"""The live view (service/recording/live.py, docs/live_view.md): a real-time demo serves
the log's topics over the Foxglove WebSocket protocol to a real client, every message
decodes against the schema advertised with it, and that schema is the log's; ``--live``
leaves the log as it is; its errors are one line and exit code 2."""

import dataclasses
import importlib.util
import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import ModuleType
from typing import IO, Any

import jsonschema
import pytest
from support import REPO

from ehfdi.cli.main import main
from ehfdi.demo import run_scenario
from ehfdi.scenario import load_scenario
from service.recording import schemas
from service.recording.live import LiveAddress, parse_address
from service.recording.reader import read_log

FAULT_STATUS = schemas.DECODED_PREFIX + "FAULT_STATUS"
FAULT_ESTIMATE = schemas.DECODED_PREFIX + "FAULT_ESTIMATE"
DECISIONS = (FAULT_STATUS, FAULT_ESTIMATE)
"""The service's decisions as it sends them (every 0.1 s and at once on a change); the
events (``/service/events``) come only with a change, which a healthy run may not have."""
WATCHED = (schemas.TOPIC_SAMPLE, schemas.TOPIC_EVENTS, *DECISIONS)


def _client() -> ModuleType:
    """scripts/live_client.py, the client the benchmark runs too."""
    spec = importlib.util.spec_from_file_location("live_client", REPO / "scripts" / "live_client.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _live_url(stderr: IO[str], timeout_s: float) -> str:
    """The address the demo prints once its live view listens."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = stderr.readline()
        if line.startswith("live view: "):
            return line.split(": ", 1)[1].strip()
        if not line:
            break
    raise AssertionError("the demo printed no live view address")


def test_a_real_client_gets_the_log_topics_decoding_against_their_schemas() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "ehfdi.cli.main", "demo", "--realtime", "--duration", "2.5",
         "--no-record", "--live", "127.0.0.1:0"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    rest: list[str] = []
    try:
        assert proc.stderr is not None and proc.stdout is not None
        url = _live_url(proc.stderr, 120.0)
        # the rest of its stderr read meanwhile (a full pipe would stall the demo)
        drain = threading.Thread(target=lambda: rest.extend(proc.stderr.readlines()))  # type: ignore[union-attr]
        drain.start()
        got = _client().watch(url, 60.0, WATCHED)
        proc.stdout.read()
        proc.wait(timeout=60)
        drain.join()
    finally:
        proc.kill()
    assert proc.returncode == 0, "".join(rest[-20:])
    assert got.closed_by_server  # the demo's end stopped the server
    advertised = {c["topic"]: c for c in got.channels.values()}
    for topic, schema in schemas.FIXED_TOPICS.items():  # the log's topics, the log's schemas
        assert json.loads(advertised[topic]["schema"]) == schema, topic
        assert advertised[topic]["encoding"] == "json"
        assert advertised[topic]["schemaEncoding"] == "jsonschema"
    assert len(got.messages.get(schemas.TOPIC_SAMPLE, [])) >= 200
    for topic in DECISIONS:
        assert len(got.messages.get(topic, [])) >= 3, topic
    for topic, messages in got.messages.items():
        validator = jsonschema.Draft202012Validator(json.loads(advertised[topic]["schema"]))
        for _, data in messages:
            validator.validate(json.loads(data))
    times = [t for t, _ in got.messages[schemas.TOPIC_SAMPLE]]
    assert times == sorted(times) and times[0] > 0  # the log's time, not the send time


def _messages(path: Path) -> dict[str, list[tuple[int, dict[str, Any]]]]:
    """Every topic's messages, but the recorder's statistics (they count the writer's
    progress, which depends on timing)."""
    log = read_log(path)
    return {topic: [(m.log_time_ns, m.data) for m in msgs] for topic, msgs in log.topics.items()
            if topic != schemas.TOPIC_RECORDER}


def test_live_leaves_the_log_as_it_is(tmp_path: Path) -> None:
    scenario = dataclasses.replace(load_scenario("L1"), duration_s=0.5)
    from ehfdi.demo import run_axes
    from service.config import load_service_config

    plain = run_scenario(scenario, record=tmp_path / "plain.mcap")
    live = run_axes([scenario], [load_service_config()], records=[tmp_path / "live.mcap"],
                    live=LiveAddress("127.0.0.1", 0))[0]
    assert live.counts.service_samples == plain.counts.service_samples == 500
    a, b = _messages(tmp_path / "plain.mcap"), _messages(tmp_path / "live.mcap")
    assert a.keys() == b.keys()
    for topic in a:
        assert a[topic] == b[topic], topic


def _taken_port() -> socket.socket:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    return s


@pytest.mark.parametrize("live, says", [
    ("127.0.0.1:http", "the port must be a number"),
    ("127.0.0.1:70000", "the port must be a number"),
    (":8765", "no host"),
    ("::1:8765", "in brackets"),
])
def test_a_bad_address_is_one_line_and_exit_2(live: str, says: str,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--duration", "0.1", "--no-record", "--live", live]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--live" in err[0] and says in err[0], err


def test_a_port_in_use_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with _taken_port() as s:
        port = s.getsockname()[1]
        assert main(["demo", "--duration", "0.1", "--no-record", "--live", str(port)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"127.0.0.1:{port}" in err[0] and "in use" in err[0], err


def test_live_is_refused_for_several_axes(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--axes", "2", "--no-record", "--live", "0"]) == 2
    assert "one axis" in capsys.readouterr().err


def test_addresses() -> None:
    assert parse_address("8765") == LiveAddress("127.0.0.1", 8765)
    assert parse_address("0.0.0.0:9000") == LiveAddress("0.0.0.0", 9000)
    assert parse_address("localhost:0") == LiveAddress("localhost", 0)
    assert parse_address("[::1]:8765") == LiveAddress("::1", 8765)
    with pytest.raises(ValueError, match="port"):
        parse_address("")
