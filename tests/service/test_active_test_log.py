"""The active tests in the MCAP log and the report: the test's state with every sample and
event, one ``/service/active_test`` record per finished test (once, when it appears), the
new frames decoded, a log with them replaying to MATCH, and ``ehfdi report``'s panel of the
tests' windows. The tests themselves are another module's: a pipeline here plays a script
of them over the real sim node, service node, recorder and writer process."""

import dataclasses
import json
import math
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from dbc.frame import ReceivedFrame
from dbc.messages import IsolatedFault, StandstillTest, TestState
from ehfdi.demo import run_scenario
from ehfdi.scenario import load_scenario
from ehfdi.wiring import build_axis
from service.active_tests import report as test_report
from service.config import ServiceConfig
from service.dbc_device import DbcDevice
from service.device import Frame, Measurement
from service.driver import ServiceDriver
from service.node import ServiceNode
from service.pipeline import Pipeline, StepResult
from service.recording import schemas
from service.recording.reader import read_log
from service.recording.replay import replay
from service.recording.report import write_report
from service.recording.session import open_recorder

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
REPORT = test_report.TestReport(StandstillTest.NULL_HOLD, TestState.CONFIRMED, 0.95, 1.0, 2.0,
                    IsolatedFault.INTERNAL_LEAKAGE, IsolatedFault.INTERNAL_LEAKAGE, 2e-12, 0.9,
                    1.5e-5, "leak flow at the null", {"leak_m3_per_s_pa": 2e-12,
                                                      "residual": math.nan})


class ScriptedTests(Pipeline):
    """The real pipeline; a test asked for at sample 950, running from 1000, confirmed at
    2000 (its report appended then), the permission as the bus gives it."""

    def __init__(self, cfg: ServiceConfig) -> None:
        super().__init__(cfg)
        self.state = TestState.NONE
        self.kind = StandstillTest.NONE
        self.reports: list[test_report.TestReport] = []
        self.permitted_at_start: bool | None = None

    @property
    def test_kind(self) -> StandstillTest:
        return self.kind

    @property
    def test_reports(self) -> list[test_report.TestReport]:
        return self.reports

    def step(self, t_s: float, m: Measurement, periods: int = 1, node_active: bool = True,
             spool: float | None = None) -> StepResult:
        res = super().step(t_s, m, periods, node_active, spool)
        if self.samples == 950:
            self.state = TestState.WAITING
        elif self.samples == 1000:
            self.state, self.kind = TestState.RUNNING, StandstillTest.NULL_HOLD
            self.permitted_at_start = self.test_permitted
        elif self.samples == 2001:
            self.state = TestState.CONFIRMED
            self.reports.append(REPORT)
        return res._replace(test_state=self.state)


def _run(path: Path, seconds: float) -> ServiceNode:
    """The healthy scenario frame by frame (the sim node's frames, the machine's among
    them, to the service's driver, its frames back), recorded to ``path``."""
    axis = build_axis(dataclasses.replace(load_scenario("healthy"), duration_s=seconds))
    cfg = axis.service_cfg
    node = axis.sim_node(lockstep=False)
    svc = ServiceNode(ScriptedTests(cfg), cfg, axis.codec, DbcDevice(axis.codec, cfg.runtime))
    recorder = open_recorder(path, cfg, axis.codec, {"scenario": "healthy"}, lossless=True)
    sent: list[Frame] = []
    driver = ServiceDriver(svc, sent.append, recorder)
    for _ in range(axis.periods):
        t_s = node.sim.t_s
        for frame in node.begin_period():
            driver.receive(ReceivedFrame(t_s, *frame))
        driver.tick(t_s)
        for frame in sent:
            node.handle(*frame)
        sent.clear()
        node.end_period()
    assert recorder.close().dropped == 0
    return svc


@pytest.fixture(scope="module")
def scripted_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ServiceNode]:
    path = tmp_path_factory.mktemp("active") / "scripted.mcap"
    return path, _run(path, 3.0)


def _messages(path: Path) -> dict[str, list[dict[str, object]]]:
    """Every message by topic; the records of the service's own topics validated against
    their schemas (the bulk of the samples: every 25th)."""
    out: dict[str, list[dict[str, object]]] = {}
    validators: dict[int, jsonschema.protocols.Validator] = {}
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            data = json.loads(message.data)
            got = out.setdefault(channel.topic, [])
            got.append(data)
            assert schema is not None
            if channel.topic in (schemas.TOPIC_RX, schemas.TOPIC_TX) or (
                    channel.topic == schemas.TOPIC_SAMPLE and len(got) % 25):
                continue
            if schema.id not in validators:
                body = json.loads(schema.data)
                validators[schema.id] = jsonschema.validators.validator_for(body)(body)
            validators[schema.id].validate(data)
    return out


def test_one_record_per_finished_test_and_the_state_with_every_sample(
        scripted_log: tuple[Path, ServiceNode]) -> None:
    path, svc = scripted_log
    assert svc.pipeline.permitted_at_start is True  # type: ignore[attr-defined]
    topics = _messages(path)  # (every message validated against its schema)
    (record,) = topics[schemas.TOPIC_ACTIVE_TEST]
    want = {**REPORT.as_dict(), "estimates": {"leak_m3_per_s_pa": 2e-12, "residual": None}}
    assert record == {"t_s": pytest.approx(2.0), **want}
    samples = topics[schemas.TOPIC_SAMPLE]
    states = [s["fault"]["test_state"] for s in samples]  # type: ignore[index]
    assert states[948] == "NONE" and states[949] == "WAITING" and states[999] == "RUNNING"
    assert states[-1] == "CONFIRMED"
    assert samples[1500]["active_test"] == {"kind": "NULL_HOLD", "permitted": True}
    assert all(e["test_state"] in TestState.__members__ for e in topics[schemas.TOPIC_EVENTS])
    decoded = topics[schemas.DECODED_PREFIX + "FAULT_STATUS"]
    assert {d["TestState"] for d in decoded} == {0, 1, 2, 3}
    assert {d["TestKind"] for d in topics[schemas.DECODED_PREFIX + "FAULT_ESTIMATE"]} == {0, 1}
    assert {d["TestPermit"] for d in topics[schemas.DECODED_PREFIX + "MACHINE_STATUS"]} == {1}
    assert len(topics[schemas.DECODED_PREFIX + "FAULT_CONFIDENCE"]) == len(decoded)


def test_fault_status_went_out_at_each_change_of_the_test_s_state(
        scripted_log: tuple[Path, ServiceNode]) -> None:
    path, svc = scripted_log
    changes = [(round(c.t_s, 3), c.test_state) for c in svc.fault_history]
    assert changes == [(0.949, "WAITING"), (0.999, "RUNNING"), (2.0, "CONFIRMED")]
    log = read_log(path, topics={schemas.TOPIC_TX})
    status_id = svc.codec.frame_id("FAULT_STATUS")
    times = [m.data["clock_s"] for m in log.messages(schemas.TOPIC_TX) if m.data["id"] == status_id]
    assert {0.949, 0.999, 2.0} <= {round(t, 3) for t in times}


def test_the_report_draws_each_test_s_window(scripted_log: tuple[Path, ServiceNode],
                                             tmp_path: Path) -> None:
    path, _ = scripted_log
    md = write_report([path], tmp_path).read_text()
    png = (tmp_path / "active_tests.png").read_bytes()
    assert png[:8] == PNG_MAGIC and 10_000 < len(png) < 2_000_000
    assert "](active_tests.png)" in md
    assert "| active tests | NULL_HOLD CONFIRMED at 1.000 s |" in md


@pytest.mark.slow
def test_a_demo_log_with_a_test_permitted_over_the_bus_replays_to_match(
        cfg: ServiceConfig, tmp_path: Path) -> None:
    """The active tests on (``fdi.active_tests: on_detection``), L1: the sim node's
    MACHINE_STATUS permits them, a test runs and ends, its record is logged once and
    validates, FAULT_STATUS carried its state, and replay makes the same calls and produces
    the same frames; the report draws it."""
    path = tmp_path / "l1.mcap"
    on = dataclasses.replace(cfg, fdi=dataclasses.replace(cfg.fdi, active_tests="on_detection"))
    run_scenario(dataclasses.replace(load_scenario("L1"), duration_s=10.0), record=path,
                 service=on)
    topics = _messages(path)
    rx = {m["id"] for m in topics[schemas.TOPIC_RX]}
    tx = {m["id"] for m in topics[schemas.TOPIC_TX]}
    assert 0x210 in rx and 0x490 in tx
    records = topics[schemas.TOPIC_ACTIVE_TEST]
    assert records and len({r["started_s"] for r in records}) == len(records)
    status = [TestState(int(d["TestState"]))  # type: ignore[call-overload]
              for d in topics[schemas.DECODED_PREFIX + "FAULT_STATUS"]]
    assert TestState.RUNNING in status and status[-1].name == records[-1]["outcome"]
    r = replay(path)
    assert r.match, r.first_difference
    md = write_report([path], tmp_path / "report").read_text()
    assert f"| active tests | {records[0]['kind']} {records[0]['outcome']} at" in md
    assert (tmp_path / "report" / "active_tests.png").exists()


@pytest.mark.slow
def test_a_log_without_tests_has_no_test_figure(tmp_path: Path) -> None:
    path = tmp_path / "healthy.mcap"
    run_scenario(dataclasses.replace(load_scenario("healthy"), duration_s=3.0), record=path)
    assert not read_log(path, topics={schemas.TOPIC_ACTIVE_TEST}).messages(
        schemas.TOPIC_ACTIVE_TEST)
    md = write_report([path], tmp_path / "report").read_text()
    assert "| active tests | none |" in md
    assert not (tmp_path / "report" / "active_tests.png").exists()
