"""Tests of swarm_follow.core.plausibility: the gate refuses what no copter can do, and holds on repeats."""

from __future__ import annotations

import pytest

from swarm_follow.core import geo, wire
from swarm_follow.core.plausibility import PlausibilityGate, PlausibilityLimits

HOME = (39.4825, -0.3465)


def master(north_m: float = 0.0, *, vel_n: float = 5.0, seq: int = 1, **extra: object) -> wire.StatePacket:
    lat_deg, lon_deg = geo.offset_deg(HOME[0], HOME[1], north_m, 0.0)
    return wire.StatePacket(
        sysid=1, role=wire.Role.MASTER, seq=seq, time_boot_ms=seq, utc_us=seq, lat_e7=round(lat_deg * 1e7),
        lon_e7=round(lon_deg * 1e7), alt_rel_m=20.0, vel_n_m_s=vel_n, **extra,  # type: ignore[arg-type]
    )  # fmt: skip


def test_a_flying_master_passes_and_each_impossible_claim_is_refused() -> None:
    gate = PlausibilityGate()
    for k in range(50):  # 5 m/s north at 10 Hz
        assert gate.check(master(0.5 * k, seq=k), 0.1 * k, HOME) is None
        gate.accepted(master(0.5 * k, seq=k), 0.1 * k)
    now_s = 5.0
    # Row 3 of issue 16: lat 89.9° (5,000 km away), 500 m/s, a 100 m jump in 0.1 s, an impossible ΔV.
    lat_e7 = 899_000_000
    assert (
        gate.check(wire.StatePacket(**{**master(25.0).__dict__, "lat_e7": lat_e7}), now_s, HOME)
        == "far_from_home"
    )
    assert gate.check(master(25.0, vel_n=500.0), now_s, HOME) == "implausible_speed"
    assert gate.check(master(125.0), now_s, HOME) == "implausible_jump"
    assert (
        gate.check(master(25.0, vel_n=-20.0), now_s, HOME) == "implausible_jump"
    )  # 25 m/s reversal in 0.1 s
    assert gate.counters["far_from_home"] == 1 and gate.counters["implausible_jump"] == 2
    # Without home (no fix yet) the jump still counts; a far jump is possible after long enough.
    assert gate.check(master(125.0), now_s + 10.0, None) is None
    acc = {"flags": wire.Flags.ACCEL_VALID, "acc_n_m_s2": 30.0}
    assert gate.check(master(25.0, **acc), now_s, HOME) == "implausible_speed"


def test_repeated_refusals_quarantine_the_master_until_they_stop() -> None:
    gate = PlausibilityGate(PlausibilityLimits(hold_after=5, hold_window_s=5.0, quarantine_s=5.0))
    gate.accepted(master(0.0), 0.0)
    for k in range(4):
        assert gate.check(master(0.0, vel_n=100.0), 0.1 + 0.1 * k, HOME) == "implausible_speed"
        assert not gate.in_quarantine(0.1 + 0.1 * k)
    assert gate.check(master(0.5), 0.5, HOME) is None  # the real master still passes
    assert gate.check(master(0.0, vel_n=100.0), 0.6, HOME) == "implausible_speed"
    assert gate.in_quarantine(0.6) and gate.quarantines == 1
    assert gate.check(master(0.6), 0.7, HOME) == "quarantine"  # now even the real one: the follower holds
    assert gate.check(master(0.0, vel_n=100.0), 3.0, HOME) == "implausible_speed"  # extends it
    assert gate.check(master(1.0), 7.9, HOME) == "quarantine"
    assert gate.check(master(1.0), 8.1, HOME) is None and gate.quarantines == 1


@pytest.mark.parametrize("name", ["max_speed_m_s", "max_accel_m_s2", "max_home_distance_m", "hold_window_s"])
def test_bad_limits_are_refused(name: str) -> None:
    with pytest.raises(ValueError, match=name):
        PlausibilityLimits(**{name: 0.0})


def test_the_gates_distance_agrees_with_wgs84() -> None:
    from swarm_follow.core.plausibility import _distance_m

    for north_m, east_m in ((10.0, 0.0), (0.0, 300.0), (5000.0, -5000.0)):
        lat_deg, lon_deg = geo.offset_deg(HOME[0], HOME[1], north_m, east_m)
        exact_m = float(geo.distance_m(HOME[0], HOME[1], lat_deg, lon_deg))
        assert _distance_m(HOME[0], HOME[1], lat_deg, lon_deg) == pytest.approx(exact_m, rel=5e-3)
