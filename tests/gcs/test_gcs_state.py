"""The ground station's state without textual: broadcast senders, roles, collisions, events, panels."""

from __future__ import annotations

import math
import subprocess
import sys
from datetime import datetime

import pytest

from swarm_follow.core import wire
from swarm_follow.core.formation_frame import FormationFrame
from swarm_follow.gcs.state import COLUMNS, GcsSettings, GcsState
from swarm_follow.nodes.follower import FollowerConfig


def packet(role: wire.Role, seq: int, sysid: int = 1, slot: int = wire.SLOT_NONE) -> wire.StatePacket:
    return wire.StatePacket(sysid=sysid, role=role, seq=seq, time_boot_ms=seq, utc_us=seq, lat_e7=0, lon_e7=0,
                            alt_rel_m=0.0, slot_index=slot)  # fmt: skip


def test_the_state_loads_no_textual() -> None:
    code = "import sys, swarm_follow.gcs.state; print(sorted({'textual', 'rich'} & set(sys.modules)))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "[]"


def test_roles_from_the_broadcast_else_the_settings() -> None:
    state = GcsState(["a", "b"], GcsSettings(master_sysid=3))
    assert state.role_of(None) == ("?", None)
    assert state.role_of(3) == ("master", None)
    assert state.role_of(2) == ("?", None)
    state.on_packet(packet(wire.Role.FOLLOWER, 1, sysid=2, slot=0), 0.0)
    assert state.role_of(2) == ("follower", 0)
    assert state.master_state() is None  # no vehicle connected


def test_a_sysid_heard_in_both_roles_is_reported_once_in_events_and_health() -> None:
    state = GcsState(["a", "b"], broadcast="127.255.255.255:14650")
    sunk: list[tuple[datetime, str, str]] = []
    state.event_sinks.append(lambda stamp, line, text: sunk.append((stamp, line, text)))
    state.on_packet(packet(wire.Role.MASTER, 1), 0.0)
    state.on_packet(packet(wire.Role.MASTER, 2), 0.1)
    assert state.sysid_collisions == set()
    state.on_packet(packet(wire.Role.FOLLOWER, 7), 0.2)
    state.on_packet(packet(wire.Role.FOLLOWER, 8), 0.3)
    assert state.sysid_collisions == {1}
    assert sum("SYSID COLLISION" in e for e in state.events) == 1
    assert [line for _, line, _ in sunk] == state.events
    assert any("SYSID COLLISION" in line and "1" in line for line in state.health_lines(0.5))


def test_panels_before_anything_is_heard() -> None:
    state = GcsState(["tcp:127.0.0.1:5760"])
    cells = state.row_cells(state.states[0])
    assert list(cells) == [key for key, _ in COLUMNS]
    assert cells["link"] == ("connecting", "yellow")
    assert cells["sysid"] == ("—", None)
    lines = state.health_lines(0.0)
    assert lines[0] == "no --broadcast: roles, slots and packet rates unknown"
    assert lines[-1] == "formation RMS slot error (10 s): —"
    assert state.plan_marks() == ([], (0.0, 0.0))
    assert not state.any_armed() and state.connected() == []


def _master_packet(seq: int, heading_deg: float) -> wire.StatePacket:
    return wire.StatePacket(sysid=1, role=wire.Role.MASTER, seq=seq, time_boot_ms=100 * seq, utc_us=seq,
                            lat_e7=0, lon_e7=0, alt_rel_m=20.0, heading_rad=math.radians(heading_deg))  # fmt: skip


def _heard(state: GcsState, follower: FormationFrame, n: int) -> list[tuple[float, float]]:
    """Feed ``n`` master packets at 10 Hz (a 90° yaw step after 1 s) to the ground station and to a
    follower's own frame; (station's heading, follower's heading) after each."""
    out = []
    for seq in range(n):
        p = _master_packet(seq, 0.0 if seq < 10 else 90.0)
        state.on_packet(p, 0.1 * seq)
        follower.update(p.time_boot_ms / 1000.0, p.heading_rad, p.heading_rate_rad_s, 0.0, 0.0)
        state.update(0.1 * seq)
        assert state.frame_heading_rad is not None
        out.append((state.frame_heading_rad, follower.at(p.time_boot_ms / 1000.0).heading_rad))
    return out


def test_slots_are_laid_out_about_the_followers_formation_frame() -> None:
    """The ground station computes the followers' formation frame from the master's packets with their
    code and settings, so its slot errors are the ones they fly to: governed, the frame turns through a 90°
    yaw step over seconds, exactly as a follower's does; ungoverned it is the master's heading at once."""
    settings = GcsSettings(formation="linear", spacing_m=50.0, n_uavs=4)
    follower = FollowerConfig(
        formation="linear", spacing_m=50.0, n_uavs=4, slot_index=0
    ).make_formation_frame()
    governed = _heard(GcsState(["a"], settings), follower, 300)
    assert all(station == pytest.approx(own, abs=1e-12) for station, own in governed)
    after_1s = governed[20][0]
    assert 0.0 < after_1s < math.radians(45.0)  # turning, not jumped
    assert governed[-1][0] == pytest.approx(math.pi / 2, abs=math.radians(0.5))

    ungoverned_settings = GcsSettings(
        formation="linear", spacing_m=50.0, n_uavs=4, formation_turn_rate_deg_s=math.inf
    )
    ungoverned = _heard(GcsState(["a"], ungoverned_settings), FormationFrame("master", None), 12)
    assert ungoverned[-1][0] == pytest.approx(math.pi / 2)


def test_bad_frame_settings_are_one_line_errors() -> None:
    with pytest.raises(ValueError, match="formation heading"):
        GcsSettings(formation_heading="sideways")
    with pytest.raises(ValueError, match="follower_max_speed_h_m_s"):
        GcsSettings(follower_max_speed_h_m_s=0.0)
