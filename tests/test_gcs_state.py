"""The ground station's state without textual: broadcast senders, roles, collisions, events, panels."""

from __future__ import annotations

import subprocess
import sys
from datetime import datetime

from swarm_follow import wire
from swarm_follow.gcs.state import COLUMNS, GcsSettings, GcsState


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
