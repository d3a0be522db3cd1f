"""A log recorded by an earlier version of the service replays with this one. The log's
code detects with one-path leakage fits bounded by their own sets alone; this one bounds
them by the healthy leakages of all paths (docs/fdi.md, "Healthy leakages together"), so
the replay finds where the two decide differently, and this version still isolates the
log's fault the same way (tests/data/replay_l2.yaml says how the log was made)."""

from support import REPO

from service.recording.replay import replay

LOG = REPO / "tests" / "data" / "replay_l2_before_redesign.mcap"


def test_a_log_recorded_before_the_redesign_replays_to_match() -> None:
    r = replay(LOG)
    assert r.logged_version != r.replay_version  # it is another version's log
    assert r.log_complete and r.frames == 3060
    expected = [("detection", "UNKNOWN"), ("isolation", "INTERNAL_LEAKAGE"),
                ("accommodation_on", "INTERNAL_LEAKAGE")]
    assert [(d["kind"], d["detail"]) for d in r.logged_decisions] == expected
    assert [(d["kind"], d["detail"]) for d in r.replayed_decisions] == expected
    # the same decisions, later (no alarm in the first 2 s of a run now: detection at
    # 2.049 s against 1.506 s): the first frame that differs is found and reported
    logged = {d["kind"]: d["t_s"] for d in r.logged_decisions}
    replayed = {d["kind"]: d["t_s"] for d in r.replayed_decisions}
    assert replayed["detection"] > max(logged["detection"], 2.0)
    assert replayed["isolation"] >= logged["isolation"]
    assert not r.match and r.first_difference is not None and r.outputs_differing > 0
