"""Tests of swarm_follow.freshness: stamps that never go backwards, and a receiver memory that survives."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from swarm_follow.freshness import PLAUSIBLE_UTC_US, FreshnessError, NodeFreshness, check_state_dir

KEY = bytes(range(32))
T0_US = 1_765_000_000_000_000


class FakeClock:
    def __init__(self, now_us: int) -> None:
        self.now_us = now_us

    def __call__(self) -> int:
        return self.now_us


def test_stamps_rise_across_restarts_even_when_the_clock_goes_back(tmp_path: Path) -> None:
    path = tmp_path / "master-1.json"
    clock = FakeClock(T0_US)
    node = NodeFreshness(path, KEY, clock_us=clock)
    stamps = [node.next_stamp_us() for _ in range(5)]  # same clock reading: +1 µs each
    assert stamps == [T0_US + k for k in range(5)] and node.source == "utc"
    clock.now_us += 3_000_000
    stamps.append(node.next_stamp_us())
    writes = node.writes
    assert writes == 2  # one lease per second of stamps, not one write per packet
    # Restart with the clock set back an hour: the stamp continues above everything sent.
    clock.now_us -= 3_600_000_000
    again = NodeFreshness(path, KEY, clock_us=clock)
    assert again.next_stamp_us() > max(stamps)
    # No plausible clock and no GPS: a counter from the stored lease.
    unset = NodeFreshness(path, KEY, clock_us=FakeClock(0))
    first = unset.next_stamp_us()
    assert first > max(stamps) and unset.next_stamp_us() == first + 1 and unset.source == "counter"
    # GPS time when the host clock is unset.
    gps = NodeFreshness(None, KEY, clock_us=FakeClock(0), gps_time_us=lambda: PLAUSIBLE_UTC_US + 7)
    assert gps.next_stamp_us() == PLAUSIBLE_UTC_US + 7 and gps.source == "gps"


def test_a_new_key_starts_a_new_lifetime_and_a_corrupt_file_refuses(tmp_path: Path) -> None:
    path = tmp_path / "follower-2.json"
    node = NodeFreshness(path, KEY, clock_us=FakeClock(T0_US))
    node.next_stamp_us()
    node.save_if_due(lambda: {(1, 1): T0_US}, force=True)
    assert NodeFreshness(path, KEY).remembered() == {(1, 1): T0_US + 2_000_000}
    assert NodeFreshness(path, bytes(32)).remembered() == {}
    path.write_text("{not json")
    with pytest.raises(FreshnessError, match="corrupt"):
        NodeFreshness(path, KEY)
    path.write_text(json.dumps({"key_id": NodeFreshness(None, KEY).key_id, "sent_us": "x", "accepted": {}}))
    with pytest.raises(FreshnessError, match="corrupt"):
        NodeFreshness(path, KEY)


def test_receiver_saves_at_most_once_per_interval_and_never_lowers(tmp_path: Path) -> None:
    clock = FakeClock(T0_US)
    node = NodeFreshness(tmp_path / "f.json", KEY, clock_us=clock)
    for k in range(50):
        clock.now_us += 100_000  # 10 Hz for 5 s
        node.save_if_due(lambda k=k: {(1, 1): T0_US + k})
    assert 5 <= node.writes <= 6
    node.save_if_due(lambda: {(1, 1): 0}, force=True)
    assert node.remembered()[(1, 1)] >= T0_US + 40


def test_unwritable_state_is_refused_before_flying_and_never_fatal_in_flight(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(FreshnessError, match="not writable"):
        check_state_dir(blocker / "state")
    check_state_dir(tmp_path / "state")
    node = NodeFreshness(tmp_path / "state" / "gone" / "m.json", KEY)
    node.next_stamp_us()  # the folder vanished: counted and logged, no exception
    assert node.write_errors == 1
