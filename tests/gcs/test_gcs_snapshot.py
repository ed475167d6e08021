"""Screen snapshots of the ground station, compared structurally: the SVG export read back as text lines.

Rich (under textual) exports each run of equally styled characters as an SVG ``<text>`` at
``x = column · 12.2`` px (a 20 px font, 0.61 em per cell), one row per ``y``; putting them back on a
character grid gives the screen as the operator sees it, which the tests check for labels, rows and layout
(not pixels, so a theme or font change does not break them).
"""

from __future__ import annotations

import asyncio
import html
import re
import time
from pathlib import Path

import pytest

from swarm_follow.gcs.app import COLUMNS, GcsApp, GcsSettings
from swarm_follow.gcs.demo import demo_app, fly_swarm
from swarm_follow.sim.world import SimConfig, SimWorld

_CELL_PX = 12.2
_TEXT = re.compile(r'<text[^>]*\bx="([\d.]+)" y="([\d.]+)"[^>]*>(.*?)</text>', re.S)


def screen_lines(svg: str) -> list[str]:
    """The exported screen as text lines, top to bottom."""
    rows: dict[float, list[tuple[float, str]]] = {}
    for match in _TEXT.finditer(svg):
        x_px, y_px, text = float(match.group(1)), float(match.group(2)), html.unescape(match.group(3))
        rows.setdefault(y_px, []).append((x_px, text.replace("\xa0", " ")))
    lines = []
    for y_px in sorted(rows):
        line = ""
        for x_px, text in sorted(rows[y_px]):
            line = line.ljust(round(x_px / _CELL_PX)) + text
        lines.append(line)
    return lines


def _row_index(lines: list[str], pattern: str) -> int:
    for i, line in enumerate(lines):
        if re.search(pattern, line):
            return i
    raise AssertionError(f"no screen line matches {pattern!r}:\n" + "\n".join(lines))


async def _wait(predicate: object, timeout_s: float, what: str) -> None:
    start_s = time.monotonic()
    while not predicate():  # type: ignore[operator]
        if time.monotonic() - start_s > timeout_s:
            raise AssertionError(f"{what}: not within {timeout_s} s")
        await asyncio.sleep(0.05)


async def test_screen_snapshot_has_every_panel_label_and_row(tmp_path: Path) -> None:
    world = SimWorld(SimConfig(n_vehicles=3, ready_delay_s=0.0, speedup=5.0, physics_rate_hz=25.0))
    streams = [world.connect(i) for i in range(3)]
    settings = GcsSettings(master_sysid=1, takeoff_alt_m=5.0, refresh_period_s=0.1, stream_rate_hz=2.0)
    app = GcsApp(streams, world=world, log_dir=tmp_path, settings=settings)
    async with app.run_test(size=(170, 44)) as pilot:
        await _wait(lambda: all(s.vehicle and s.vehicle.position for s in app.states), 10.0, "connected")
        await app.execute("arm_takeoff", app.states)
        await _wait(lambda: all(world.truth(i).down_m < -4.5 for i in range(3)), 20.0, "airborne")
        await asyncio.sleep(0.6)
        await pilot.pause(0.2)
        svg = app.export_screenshot(title="swarm-follow gcs")
    (tmp_path / "gcs.svg").write_text(svg)
    lines = screen_lines(svg)
    text = "\n".join(lines)
    header = _row_index(lines, r"sysid\s+role\s+mode\s+armed")
    for _, label in COLUMNS:
        assert label in lines[header], label
    rows = [_row_index(lines, rf"^\s*{sysid}\s+(master|\?)\s+GUIDED\s+ARMED\s+3D/\d+") for sysid in (1, 2, 3)]
    assert header < rows[0] < rows[1] < rows[2]
    assert re.search(r"^\s*1\s+master\s", lines[rows[0]])
    for row in rows:
        assert re.search(r"\s5\.0\s", lines[row])  # altitude 5.0 m
        assert "arm_takeoff: MAV_RESULT_ACCEPTED" in lines[row]
    plan_top = _row_index(lines, r"plan \(north up\)")
    assert "swarm health" in lines[plan_top]
    assert plan_top > rows[2]
    assert re.search(r"N↑\s+\|-+\| = [\d.]+ m", text)
    plan_rows = [line for line in lines[plan_top + 2 : plan_top + 30] if re.search(r"│.*M.*2.*3.*│", line)]
    assert plan_rows, "the plan shows the master and both vehicles on one row (they stand in a line east)"
    assert "no --broadcast" in text and "formation RMS slot error (10 s)" in text
    events_top = _row_index(lines, r"─ events ─")
    assert events_top > plan_top
    assert re.search(r"arm \+ take off sysid 3: MAV_RESULT_ACCEPTED", text)
    footer = lines[-1]
    for key_label in ("arm+takeoff all", "land all", "RTL all", "hold all", "EMERGENCY STOP", "quit"):
        assert key_label in footer


@pytest.mark.slow
async def test_real_swarm_on_screen(tmp_path: Path) -> None:
    """The project's own master and follower nodes fly; the screen shows their roles, slots and health."""
    app, world, broadcast = demo_app(3, speedup=2.0, log_dir=tmp_path)
    async with app.run_test(size=(170, 46)) as pilot:
        swarm = asyncio.create_task(fly_swarm(world, broadcast))
        try:
            await _wait(
                lambda: sum(1 for s in app.station.senders.values() if s.packet.flags & 8) == 3,
                150.0,
                "3 followers IN_SLOT",
            )
            await asyncio.sleep(11.0)  # the RMS window (10 s) then holds only in-slot flight
            # A follower may step out of its 3 m IN_SLOT band for a moment (a loaded host, at speedup 2):
            # the screen must show the whole swarm in slot within 30 s, not at one chosen instant.
            deadline_s = time.monotonic() + 30.0
            while True:
                await pilot.pause(0.2)
                text = "\n".join(screen_lines(app.export_screenshot()))
                missing = _missing_rows(text)
                if not missing or time.monotonic() > deadline_s:
                    break
                await asyncio.sleep(1.0)
            now_s = asyncio.get_running_loop().time()
            rms = app.station.formation_rms.rms(now_s)
        finally:
            swarm.cancel()
            with pytest.raises(asyncio.CancelledError):
                await swarm
    assert not missing, f"not on screen: {missing}\n{text}"
    assert rms is not None and rms < 5.0


def _missing_rows(text: str) -> list[str]:
    """The rows and health lines of the 3-follower swarm that the screen ``text`` does not show."""
    wanted = [r"^\s*1\s+master\s+GUIDED\s+ARMED", r"master 1: [\d.]+ Hz, loss [\d.]+ %"]
    for sysid in (2, 3, 4):
        wanted.append(rf"^\s*{sysid}\s+follower \d\s+GUIDED\s+ARMED")
        wanted.append(rf"follower {sysid} slot \d: [\d.]+ Hz, loss [\d.]+ %, IN_SLOT")
    return [pattern for pattern in wanted if not re.search(pattern, text, re.M)]
