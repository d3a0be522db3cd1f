"""A log recorded by an earlier version of the service replays exactly with this one: the
redesign into peers, a composition root and one driver loop changed no frame and no
decision (tests/data/replay_l2.yaml says how the log was made)."""

from support import REPO

from service.recording.replay import replay

LOG = REPO / "tests" / "data" / "replay_l2_before_redesign.mcap"


def test_a_log_recorded_before_the_redesign_replays_to_match() -> None:
    r = replay(LOG)
    assert r.logged_version != r.replay_version  # it is another version's log
    assert r.log_complete and r.frames == 3060
    assert r.frames_match and r.outputs_differing == 0, r.first_difference
    assert r.decisions_match, (r.logged_decisions, r.replayed_decisions)
    assert [(d["kind"], d["detail"]) for d in r.replayed_decisions] == [
        ("detection", "UNKNOWN"), ("isolation", "INTERNAL_LEAKAGE"),
        ("accommodation_on", "INTERNAL_LEAKAGE")]
    assert r.match
