"""The machine's permission in the composition root's frame-by-frame runs: the sim node
grants it on the DBC profile (its MACHINE_STATUS beside the node's frames) and on the CiA
408 profile (beside the valve's PDOs); the service withdraws it when the frames stop."""

import dataclasses

import pytest

from dbc.codec import Codec
from ehfdi.cia408_loop import run_cia408_loop
from ehfdi.frame_loop import BusFrame, run_frame_loop
from ehfdi.scenario import load_scenario

MACHINE_ID = Codec().frame_id("MACHINE_STATUS")
SHORT = dataclasses.replace(load_scenario("healthy"), duration_s=0.3)


def test_the_dbc_loop_runs_with_the_permission_granted() -> None:
    r = run_frame_loop(SHORT)
    assert r.node.machine.sent == 30
    assert r.service.pipeline.test_permitted and r.service.permit.last_s is not None
    assert r.service.rejected.counter == 0 and r.service.rejected.crc == 0


def test_machine_frames_lost_withdraw_it_after_the_timeout() -> None:
    """MACHINE_STATUS lost from 0.2 s on: the permission goes once 50 ms passed after the
    last frame (the loop's clock is the simulator's); the axis's own frames are untouched."""

    def fate(k: int, frame: BusFrame) -> int | None:
        return None if frame[0] == MACHINE_ID and k >= 200 else 0

    r = run_frame_loop(SHORT, to_service=fate)
    assert r.to_service.lost == 10 and r.service.permit.last_s == pytest.approx(0.19)
    assert not r.service.pipeline.test_permitted
    assert r.service.comm_fault.name == "OK" and r.service.timeouts == 0
    # up to 0.24 s it holds
    r = run_frame_loop(dataclasses.replace(SHORT, duration_s=0.24), to_service=fate)
    assert r.service.pipeline.test_permitted and r.service.t_s == pytest.approx(0.239)


def test_the_cia408_loop_runs_with_the_permission_granted() -> None:
    r = run_cia408_loop(SHORT)
    assert r.service.pipeline.test_permitted
    assert r.device.rejected.counter == 0 and r.device.rejected.crc == 0
    assert MACHINE_ID in r.device.frame_ids()
