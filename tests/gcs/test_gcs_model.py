"""The ground station's pure model: link levels, broadcast rate/loss, RMS window, slots, plan raster."""

from __future__ import annotations

import math

import pytest

from swarm_follow.core import formations
from swarm_follow.gcs.commands import COMMANDS, action_for
from swarm_follow.gcs.model import (
    FormationSpec,
    PlanMark,
    RmsWindow,
    SeqStats,
    link_level,
    nice_scale_m,
    render_plan,
)


def test_link_level_thresholds() -> None:
    assert link_level(0.5, 2.0, 5.0) == "ok"
    assert link_level(2.0, 2.0, 5.0) == "amber"
    assert link_level(4.99, 2.0, 5.0) == "amber"
    assert link_level(5.0, 2.0, 5.0) == "red"
    assert link_level(math.inf, 2.0, 5.0) == "red"
    assert link_level(math.nan, 2.0, 5.0) == "red"


def test_seq_stats_rate_and_loss_from_sequence_numbers() -> None:
    stats = SeqStats(window_s=5.0)
    # 10 Hz for 10 s, every 10th packet lost: 10 % loss, 9 Hz received
    for k in range(100):
        if k % 10 != 3:
            stats.add(k, 0.1 * k)
    now_s = 9.95
    loss = stats.loss(now_s)
    assert loss is not None and loss == pytest.approx(0.1, abs=0.025)
    assert stats.rate_hz(now_s) == pytest.approx(9.0, abs=0.3)


def test_seq_stats_duplicates_restart_and_silence() -> None:
    stats = SeqStats(window_s=2.0)
    assert stats.loss(0.0) is None and stats.rate_hz(0.0) == 0.0
    for k in range(20):
        stats.add(5000 + k, 0.1 * k)
        stats.add(5000 + k, 0.1 * k + 0.01)  # every packet duplicated
    assert stats.duplicates == 20
    assert stats.loss(1.95) == pytest.approx(0.0)
    stats.add(0, 2.0)  # the sender restarted: a fresh window, not 5000 "lost" packets
    stats.add(1, 2.1)
    assert stats.restarts == 1
    assert stats.loss(2.1) == pytest.approx(0.0)
    assert stats.rate_hz(10.0) == 0.0  # silent for longer than the window


def test_seq_stats_startup_rate_uses_elapsed_time() -> None:
    stats = SeqStats(window_s=5.0)
    for k in range(11):
        stats.add(k, 0.2 * k)  # 5 Hz for 2 s
    assert stats.rate_hz(2.0) == pytest.approx(5.0, rel=0.01)


def test_rms_window_forgets_old_samples() -> None:
    rms = RmsWindow(window_s=10.0)
    assert rms.rms(0.0) is None
    rms.add(0.0, 100.0)
    for k in range(1, 11):
        rms.add(float(k), 3.0 if k % 2 else 4.0)
    rms.add(11.0, math.nan)  # ignored
    # at t = 11 the 100 m sample (t = 0) is outside the last 10 s
    assert rms.count(11.0) == 10
    assert rms.rms(11.0) == pytest.approx(math.sqrt((9 + 16) / 2))


def test_formation_spec_slots_rotate_with_heading() -> None:
    spec = FormationSpec("linear", 50.0, 3)  # slots at right = -50, 0 (master), +50
    assert spec.master_slot() == 1
    north_m, east_m = spec.slot_ned_m(0, 100.0, 200.0, 0.0)
    assert (north_m, east_m) == pytest.approx((100.0, 150.0))  # heading north: slot 0 is west
    north_m, east_m = spec.slot_ned_m(0, 100.0, 200.0, math.pi / 2)
    assert (north_m, east_m) == pytest.approx((150.0, 200.0))  # heading east: left is north
    offsets = formations.get_formation("linear").body_offsets(3, 50.0)
    assert spec.offsets_body_m()[2] == pytest.approx(tuple(offsets[2] - offsets[1]))
    with pytest.raises(ValueError, match="outside"):
        spec.slot_ned_m(3, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="unknown formation"):
        FormationSpec("blob", 50.0, 3)
    with pytest.raises(ValueError, match="spacing"):
        FormationSpec("linear", -1.0, 3)


def test_nice_scale_series() -> None:
    assert nice_scale_m(0.7) == pytest.approx(1.0)
    assert nice_scale_m(1.0) == pytest.approx(1.0)
    assert nice_scale_m(1.1) == pytest.approx(2.0)
    assert nice_scale_m(3.0) == pytest.approx(5.0)
    assert nice_scale_m(7.0) == pytest.approx(10.0)
    assert nice_scale_m(0.03) == pytest.approx(0.05)


def test_render_plan_north_up_east_right_and_fits_every_mark() -> None:
    marks = [
        PlanMark(0.0, 0.0, "M"),
        PlanMark(100.0, 0.0, "N"),  # 100 m north
        PlanMark(0.0, 100.0, "E"),  # 100 m east
        PlanMark(-30.0, -60.0, "x"),
        PlanMark(math.nan, 0.0, "?"),  # not drawn
    ]
    raster = render_plan(marks, 41, 21)
    (m_row, m_col), (n_row, n_col), (e_row, e_col) = (raster.find(c)[0] for c in "MNE")
    assert (m_row, m_col) == (10, 20)  # centred
    assert n_col == m_col and n_row < m_row  # north is up
    assert e_row == m_row and e_col > m_col  # east is right
    assert raster.find("x") and not raster.find("?")
    assert raster.m_per_row == pytest.approx(2 * raster.m_per_col)
    assert raster.m_per_col == nice_scale_m(100.0 / 20.0)
    # the distances come out in the scale shown
    assert (e_col - m_col) * raster.m_per_col == pytest.approx(100.0, abs=raster.m_per_col)
    assert (m_row - n_row) * raster.m_per_row == pytest.approx(100.0, abs=raster.m_per_row)
    with pytest.raises(ValueError):
        render_plan(marks, 2, 10)


def test_marks_not_to_fit_do_not_change_the_scale() -> None:
    near = [PlanMark(0.0, 0.0, "M"), PlanMark(0.0, 10.0, "2")]
    far_trail = [PlanMark(0.0, 5000.0, "·", fit=False)]
    assert render_plan(near + far_trail, 41, 21).m_per_col == render_plan(near, 41, 21).m_per_col
    assert not render_plan(near + far_trail, 41, 21).find("·")  # off the edge: clipped


def test_later_marks_draw_over_earlier_ones() -> None:
    raster = render_plan([PlanMark(0.0, 0.0, "·"), PlanMark(0.0, 0.0, "3")], 11, 5)
    assert raster.find("3") and not raster.find("·")


def test_commands_table_and_unknown_command() -> None:
    assert COMMANDS["emergency_stop"].typed_confirmation == "KILL"
    assert COMMANDS["follow_start"].followers_only and COMMANDS["follow_stop"].followers_only
    assert not COMMANDS["land"].followers_only
    for name in COMMANDS:
        assert callable(action_for(name, takeoff_alt_m=5.0))
    with pytest.raises(ValueError, match="unknown command"):
        action_for("dance", takeoff_alt_m=5.0)
