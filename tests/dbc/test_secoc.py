"""Fault injection is privileged: enabled by config, from the configured id only, and with a
key configured only with a valid truncated MAC and a fresh freshness value (dbc/secoc.py)."""

import dataclasses
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from support import node_running

from dbc.codec import Codec
from dbc.messages import FaultInject, FaultInjectAck, FaultKind, InjectAction, InjectResult
from dbc.secoc import FRESHNESS_UNIT_S, InjectKeyError, freshness_value, load_key, mac24
from ehfdi.cli.main import main as ehfdi
from sim_node.config import NodeConfig
from sim_node.node import SimNode
from sim_node.params import PlantConfig
from sim_node.simulator import Simulator

CODEC = Codec()
KEY = bytes(range(16))
INJECT_ID = CODEC.frame_id("FAULT_INJECT")


class Clock:
    def __init__(self, t: float = 1.7e9) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def _request(fv: int, key: bytes | None, magnitude: float = 5e-12) -> tuple[int, bytes]:
    req = FaultInject(FaultKind.INTERNAL_LEAKAGE, InjectAction.INJECT, 0.0, magnitude, fv & 0xFF, 0)
    arb, data = CODEC.encode(req)
    if key is not None:
        arb, data = CODEC.encode(dataclasses.replace(req, mac=mac24(key, arb, data, fv)))
    return arb, data


def _ack(node: SimNode, frame: tuple[int, bytes]) -> InjectResult:
    (reply,) = node.handle(*frame)
    ack = CODEC.decode(*reply)
    assert isinstance(ack, FaultInjectAck)
    return ack.result


def _node(plant: PlantConfig, clock: Clock, key: bytes | None = KEY, **cfg: object) -> SimNode:
    return SimNode(Simulator(plant, 1), NodeConfig(**cfg), CODEC, lockstep=True,  # type: ignore[arg-type]
                   key=key, wall_clock=clock)


def test_valid_mac_and_fresh_value_accepted_replay_refused(plant: PlantConfig) -> None:
    clock = Clock()
    node = _node(plant, clock)
    fv = freshness_value(clock)
    frame = _request(fv, KEY)
    assert _ack(node, frame) is InjectResult.ACCEPTED
    assert FaultKind.INTERNAL_LEAKAGE in node.sim.faults.active
    node.sim.clear(None)
    assert _ack(node, frame) is InjectResult.STALE_FRESHNESS  # the same frame again
    clock.t += 0.5
    assert _ack(node, frame) is InjectResult.STALE_FRESHNESS  # ... later: still refused
    assert not node.sim.faults.active
    assert _ack(node, _request(freshness_value(clock), KEY)) is InjectResult.ACCEPTED
    assert node.injections_refused == {"STALE_FRESHNESS": 2}


def test_bad_mac_unauthenticated_and_old_requests_refused(plant: PlantConfig) -> None:
    clock = Clock()
    node = _node(plant, clock)
    fv = freshness_value(clock)
    assert _ack(node, _request(fv, bytes(16))) is InjectResult.BAD_MAC      # another key
    assert _ack(node, _request(fv, None)) is InjectResult.BAD_MAC           # no MAC at all
    arb, data = _request(fv, KEY)
    tampered = data[:2] + bytes([data[2] ^ 0x01]) + data[3:]                 # magnitude changed
    assert _ack(node, (arb, tampered)) is InjectResult.BAD_MAC
    recorded = _request(fv - round(5.0 / FRESHNESS_UNIT_S), KEY)             # 5 s old
    assert _ack(node, recorded) in (InjectResult.BAD_MAC, InjectResult.STALE_FRESHNESS)
    ahead = _request(fv + round(1.2 / FRESHNESS_UNIT_S), KEY)                # beyond the window
    assert _ack(node, ahead) is InjectResult.STALE_FRESHNESS
    assert not node.sim.faults.active


def test_disabled_and_wrong_sender_refused(plant: PlantConfig) -> None:
    clock = Clock()
    frame = _request(freshness_value(clock), KEY)
    assert _ack(_node(plant, clock, injection_enabled=False), frame) is InjectResult.INJECTION_DISABLED
    assert _ack(_node(plant, clock, injection_id=0x6E0), frame) is InjectResult.WRONG_SENDER
    open_node = _node(plant, clock, key=None)  # no key configured: enabled is enough
    assert _ack(open_node, _request(0, None)) is InjectResult.ACCEPTED


def test_keys_come_from_a_file_or_the_environment(tmp_path: Path) -> None:
    f = tmp_path / "key.hex"
    f.write_text(KEY.hex() + "\n")
    assert load_key(f) == KEY
    assert load_key(None, {"EHFDI_INJECT_KEY": KEY.hex()}) == KEY
    assert load_key(None, {}) is None
    f.write_text("abcd")
    with pytest.raises(InjectKeyError, match="at least 16"):
        load_key(f)
    f.write_text("not hex")
    with pytest.raises(InjectKeyError, match="hex"):
        load_key(f)


@pytest.fixture
def keyed_node(plant: PlantConfig, tmp_path: Path) -> Iterator[tuple[str, SimNode, Path]]:
    key_file = tmp_path / "inject.key"
    key_file.write_text(KEY.hex())
    node = SimNode(Simulator(plant, 1), NodeConfig(injection_key_file=str(key_file)), CODEC,
                   lockstep=True)
    with node_running(node) as (channel, _):
        yield channel, node, key_file


def test_ehfdi_inject_authenticates_with_a_key_file_or_the_environment(
        keyed_node: tuple[str, SimNode, Path], capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    channel, node, key_file = keyed_node
    # (a generous ack timeout: the test is about authentication; under CPU load the node's
    # thread answered after the default 1 s, exit 1 instead of 3)
    bus = ["--timeout", "10", "-i", "virtual", "-c", channel]
    monkeypatch.delenv("EHFDI_INJECT_KEY", raising=False)
    assert ehfdi(["inject", "L1", *bus]) == 3  # unauthenticated: refused
    assert "BAD_MAC" in capsys.readouterr().err
    assert ehfdi(["inject", "L1", "--key-file", str(key_file), *bus]) == 0
    assert FaultKind.INTERNAL_LEAKAGE in node.sim.faults.active
    monkeypatch.setenv("EHFDI_INJECT_KEY", KEY.hex())
    assert ehfdi(["inject", "L1", "--clear", *bus]) == 0
    assert not node.sim.faults.active
    # never the key itself on the command line
    with pytest.raises(SystemExit):
        ehfdi(["inject", "L1", "--key", KEY.hex(), *bus])
    assert os.environ["EHFDI_INJECT_KEY"] == KEY.hex()


def test_back_to_back_injections_in_one_freshness_unit_are_retried(
        keyed_node: tuple[str, SimNode, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    """Two requests within the clock's 10 ms freshness unit: the node refuses the second
    as STALE_FRESHNESS (each FV is accepted once); ``ehfdi inject`` then sends it again
    with the next FV (this was a flaky test before: two injections in a row)."""
    from ehfdi.cli import inject as inject_cli

    channel, node, key_file = keyed_node
    now = freshness_value()
    values = iter([now, now, now + 1, now + 1])
    monkeypatch.setattr(inject_cli, "freshness_value", lambda: next(values))
    bus = ["--timeout", "10", "-i", "virtual", "-c", channel, "--key-file", str(key_file)]
    assert ehfdi(["inject", "L1", *bus]) == 0
    assert ehfdi(["inject", "L1", "--clear", *bus]) == 0
    assert not node.sim.faults.active
    assert node.injections_refused.get("STALE_FRESHNESS", 0) == 1
