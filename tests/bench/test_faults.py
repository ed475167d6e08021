"""The fault-injection table's machinery on one real case (the whole table: `swarm-follow bench --faults`)."""

from types import SimpleNamespace

import pytest

from swarm_follow.bench.faults import CASES, FaultCase, fly_case, mission_separation_m


def test_cases_cover_the_issue_list() -> None:
    names = " ".join(c.name for c in CASES)
    for needle in ("loss 10", "loss 30", "loss 50", "silence", "duplicates", "reordering", "latency 500"):
        assert needle in names


def test_a_silenced_case_holds_keeps_apart_and_lands() -> None:
    row = fly_case(FaultCase("2 s silence every 20 s", silence_every_s=20.0))
    assert row["all_landed"]
    assert row["holds"] >= 3  # every silence longer than the master timeout makes each follower hold
    assert row["min_separation_truth_m"] >= 5.0
    assert row["rms_error_m"] < 6.0


def test_the_true_separation_is_the_closest_pair_once_the_mission_flies() -> None:
    positions = [(0.0, 0.0, -10.0), (30.0, 0.0, -10.0), (30.0, 4.0, -13.0)]
    world = SimpleNamespace(vehicles=positions, world_ned=lambda i: positions[i])
    assert mission_separation_m(world, {}) is None
    assert mission_separation_m(world, {"master": SimpleNamespace(phase="takeoff")}) is None
    assert mission_separation_m(world, {"master": SimpleNamespace(phase="mission")}) == pytest.approx(5.0)
