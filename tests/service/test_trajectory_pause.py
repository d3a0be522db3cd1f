"""The reference paused for an active test (``Trajectory.ramp_rate``): it slows to rest along
its own path and speeds up again from where it stopped, its derivatives those of the
time-scaled path (checked by finite differences), continuous across the ramps' ends."""

import numpy as np
import pytest

from service.trajectory import Trajectory, TrajectoryConfig, TrajectoryPoint

RAMP_S = 0.3
STOP_AT_S, GO_AT_S = 1.7, 3.1


def _config(kind: str) -> TrajectoryConfig:
    return TrajectoryConfig(kind=kind, taper_s=1.0, move_s=0.8, dwell_s=0.5,
                            multisine_amplitudes_m=(0.01, 0.004),
                            multisine_frequencies_hz=(0.7, 2.3))


def _paused(kind: str, until_s: float = np.inf) -> Trajectory:
    """The trajectory as the pipeline holds it at ``until_s``: the rate changes made by then
    (it is sampled at the present, never before its last change)."""
    tr = Trajectory(_config(kind))
    for at_s, rate in ((STOP_AT_S, 0.0), (GO_AT_S, 1.0)):
        if at_s <= until_s:
            tr.ramp_rate(at_s, rate, RAMP_S)
    return tr


def _rows(p: TrajectoryPoint) -> np.ndarray:
    return np.array([p.position_m, p.velocity_m_per_s, p.acceleration_m_per_s2, p.jerk_m_per_s3])


@pytest.mark.parametrize("kind", ["sine", "point_to_point", "multisine"])
def test_the_paused_reference_is_the_time_scaled_path(kind: str) -> None:
    h = 1e-6
    for t in np.linspace(0.05, 4.5, 90):
        tr = _paused(kind, t - h)
        a, b, c = tr.sample(t - h), tr.sample(t), tr.sample(t + h)
        assert (c.position_m - a.position_m) / (2 * h) == pytest.approx(b.velocity_m_per_s, abs=1e-6)
        assert (c.velocity_m_per_s - a.velocity_m_per_s) / (2 * h) == pytest.approx(
            b.acceleration_m_per_s2, abs=1e-5)
        edges = (STOP_AT_S, STOP_AT_S + RAMP_S, GO_AT_S, GO_AT_S + RAMP_S)
        if min(abs(t - e) for e in edges) > 2 * h:  # (the jerk steps at the ramps' ends)
            assert (c.acceleration_m_per_s2 - a.acceleration_m_per_s2) / (2 * h) == pytest.approx(
                b.jerk_m_per_s3, abs=1e-3, rel=1e-5)


@pytest.mark.parametrize("kind", ["sine", "point_to_point", "multisine"])
def test_it_rests_where_it_stopped_and_goes_on_from_there(kind: str) -> None:
    stopped, plain = _paused(kind, STOP_AT_S), Trajectory(_config(kind))
    end_s = STOP_AT_S + RAMP_S
    assert not stopped.at_rest(end_s - 1e-3) and stopped.at_rest(end_s)
    rest = stopped.sample(end_s)
    assert (rest.velocity_m_per_s, rest.acceleration_m_per_s2) == (0.0, 0.0)
    for t in np.linspace(end_s, GO_AT_S, 7):
        assert stopped.sample(t) == rest
    # along its own path: the rest is the unpaused path half a ramp after the stop began
    assert rest.position_m == pytest.approx(plain.sample(STOP_AT_S + RAMP_S / 2).position_m,
                                            abs=1e-12)
    # continuous at each end of each ramp
    for edge in (STOP_AT_S, end_s, GO_AT_S, GO_AT_S + RAMP_S):
        tr = _paused(kind, edge - 1e-9)
        assert _rows(tr.sample(edge - 1e-9))[:3] == pytest.approx(
            _rows(tr.sample(edge + 1e-9))[:3], abs=1e-7)
    # after the go ramp: the unpaused path, late by the rest and half of each ramp
    going = _paused(kind)
    late_s = GO_AT_S - end_s + RAMP_S
    assert going.paused_s == pytest.approx(GO_AT_S - (STOP_AT_S + RAMP_S / 2))
    for t in np.linspace(GO_AT_S + RAMP_S + 1e-6, GO_AT_S + 2.0, 9):  # (jerk steps at the end)
        assert _rows(going.sample(t)) == pytest.approx(_rows(plain.sample(t - late_s)), abs=1e-9)


def test_a_stop_at_once_freezes_the_reference() -> None:
    tr = Trajectory(TrajectoryConfig())
    tr.ramp_rate(1.3, 0.0, 0.0)
    assert tr.at_rest(1.3)
    assert tr.sample(1.3).position_m == tr.sample(2.0).position_m
    assert tr.sample(2.0).velocity_m_per_s == 0.0
