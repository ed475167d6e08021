"""Metrics against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_follow.core import metrics


def straight_master(
    speed_m_s: float = 5.0, duration_s: float = 20.0, dt_s: float = 0.1, heading_rad: float = 0.0
):
    t = np.arange(0.0, duration_s + 1e-9, dt_s)
    ned = np.column_stack(
        [speed_m_s * t * math.cos(heading_rad), speed_m_s * t * math.sin(heading_rad), -20 + 0 * t]
    )
    return t, ned, np.full(t.size, heading_rad)


def slot_error_m(*args: object, horizontal: bool = False) -> np.ndarray:
    """The slot distance as the summaries take it: the length of :func:`metrics.slot_error_ned_m`."""
    return metrics.error_norm_m(metrics.slot_error_ned_m(*args), horizontal=horizontal)  # type: ignore[arg-type]


def test_follower_exactly_on_slot_has_zero_error() -> None:
    mt, mp, mh = straight_master()
    # follower 50 m to the right of a master heading north = 50 m east; sampled at other times than the master
    ft = np.arange(0.05, 19.9, 0.13)
    fp = np.column_stack([5.0 * ft, np.full(ft.size, 50.0), np.full(ft.size, -20.0)])
    err = slot_error_m(mt, mp, mh, ft, fp, (50.0, 0.0))
    assert np.max(err) < 1e-9


def test_offset_by_three_metres_gives_three() -> None:
    mt, mp, mh = straight_master(heading_rad=math.pi / 2)  # master flies east, heading east
    ft = np.arange(0.0, 20.0, 0.25)
    # slot: 50 m behind (forward = -50) = 50 m west of the master; follower 3 m above the slot
    fp = np.column_stack([np.zeros(ft.size), 5.0 * ft - 50.0, np.full(ft.size, -23.0)])
    err = slot_error_m(mt, mp, mh, ft, fp, (0.0, -50.0))
    assert err == pytest.approx(np.full(ft.size, 3.0))
    assert slot_error_m(mt, mp, mh, ft, fp, (0.0, -50.0), horizontal=True) == pytest.approx(0.0, abs=1e-9)
    # the same 3 m expressed as a down offset of the slot gives zero
    assert np.max(slot_error_m(mt, mp, mh, ft, fp, (0.0, -50.0), -3.0)) < 1e-9
    s = metrics.summarize_errors(err)
    assert s["rms_error_m"] == pytest.approx(3.0)
    assert s["p95_error_m"] == pytest.approx(3.0)
    assert s["max_error_m"] == pytest.approx(3.0)
    assert s["mean_error_m"] == pytest.approx(3.0)
    assert s["n_samples"] == ft.size


def test_rotation_formula_matches_the_architecture_convention() -> None:
    # heading 90° (east): right of the master is south, forward is east
    slot = metrics.slot_position_ned_m([[0.0, 0.0, 0.0]], [math.pi / 2], (10.0, 0.0))
    assert slot[0] == pytest.approx([-10.0, 0.0, 0.0])
    slot = metrics.slot_position_ned_m([[0.0, 0.0, 0.0]], [math.pi / 2], (0.0, 10.0))
    assert slot[0] == pytest.approx([0.0, 10.0, 0.0])
    # per-sample offsets
    slots = metrics.slot_position_ned_m(
        np.zeros((2, 3)), [0.0, 0.0], np.array([[1.0, 0.0], [0.0, 2.0]]), [0.0, 5.0]
    )
    assert slots == pytest.approx(np.array([[0.0, 1.0, 0.0], [2.0, 0.0, 5.0]]))


def test_heading_interpolation_across_the_wrap() -> None:
    """A master hovering at the origin turns from 170° to -170° (through 180°, +20°) in 2 s."""
    mt = np.array([0.0, 2.0])
    mp = np.zeros((2, 3))
    mh = np.array([math.radians(170.0), math.radians(-170.0)])
    _, h = metrics.interpolate_pose(mt, mp, mh, [1.0])
    assert abs(math.remainder(h[0] - math.pi, 2 * math.pi)) < 1e-12  # 180°, not 0° (the long way)
    # a follower in the slot 50 m ahead of the master at heading 180° (i.e. 50 m south) has zero error
    err = slot_error_m(mt, mp, mh, [1.0], [[-50.0, 0.0, 0.0]], (0.0, 50.0))
    assert err[0] == pytest.approx(0.0, abs=1e-9)
    # interpolating naively (170 → -170 the long way through 0°) would have put the slot 50 m north
    naive = metrics.slot_position_ned_m(mp[:1], [0.0], (0.0, 50.0))
    assert np.linalg.norm(naive[0] - [-50.0, 0.0, 0.0]) == pytest.approx(100.0)


def test_rotating_master_slot_swings_around() -> None:
    """Master at the origin yawing at 15°/s over ±π several times; a follower riding the slot has zero error."""
    mt = np.arange(0.0, 60.0, 0.5)
    psi_unwrapped = math.radians(15.0) * mt
    mh = (psi_unwrapped + math.pi) % (2 * math.pi) - math.pi  # as logged: wrapped
    mp = np.zeros((mt.size, 3))
    ft = np.arange(0.1, 59.0, 0.3)
    psi_f = math.radians(15.0) * ft
    right, fwd = 20.0, 0.0
    fp = np.column_stack(
        [-right * np.sin(psi_f) + fwd * np.cos(psi_f), right * np.cos(psi_f), np.zeros(ft.size)]
    )
    err = slot_error_m(mt, mp, mh, ft, fp, (right, fwd))
    assert np.max(err) < 1e-9


def test_samples_outside_the_master_log_are_nan_and_ignored() -> None:
    mt, mp, mh = straight_master(duration_s=10.0)
    ft = np.array([-1.0, 0.0, 5.0, 10.0, 11.0])
    fp = np.column_stack([5.0 * ft + 1.0, np.zeros(5), np.full(5, -20.0)])
    err = slot_error_m(mt, mp, mh, ft, fp, (0.0, 0.0))
    assert np.isnan(err[0]) and np.isnan(err[-1])
    assert err[1:4] == pytest.approx(1.0)
    assert metrics.summarize_errors(err)["n_samples"] == 3
    empty = metrics.summarize_errors([])
    assert empty["n_samples"] == 0 and math.isnan(empty["rms_error_m"])


def test_summary_statistics_hand_computed() -> None:
    err = np.array([0.0, 3.0, 4.0, np.nan])
    s = metrics.summarize_errors(err)
    assert s["rms_error_m"] == pytest.approx(math.sqrt(25 / 3))
    assert s["mean_error_m"] == pytest.approx(7 / 3)
    assert s["max_error_m"] == 4.0
    assert s["p95_error_m"] == pytest.approx(np.percentile([0, 3, 4], 95))


def test_bad_shapes_raise() -> None:
    mt, mp, mh = straight_master()
    with pytest.raises(ValueError, match="follower_ned_m"):
        slot_error_m(mt, mp, mh, [1.0, 2.0], [[0.0, 0.0, 0.0]], (0.0, 0.0))
    with pytest.raises(ValueError, match="offset_body_m"):
        slot_error_m(mt, mp, mh, [1.0], [[0.0, 0.0, 0.0]], (0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="non-decreasing"):
        metrics.interpolate_pose([1.0, 0.0], np.zeros((2, 3)), [0.0, 0.0], [0.5])


def test_belief_error() -> None:
    f = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    b = np.array([[3.0, 4.0, 0.0], [1.0, 1.0, 3.0]])
    assert metrics.belief_error_m(f, b) == pytest.approx([5.0, 2.0])
    assert metrics.belief_error_m(f, b, horizontal=True) == pytest.approx([5.0, 0.0])


def test_time_to_settle() -> None:
    t = np.arange(0.0, 20.0, 0.5)
    err = np.where(t < 4.0, 10.0, 0.5)
    err[t == 8.0] = 2.0  # a blip resets the hold
    assert metrics.time_to_settle_s(t, err, 1.0, 4.0) == pytest.approx(8.5)  # 4.0..7.5 lasts only 3.5 s
    assert metrics.time_to_settle_s(t, err, 1.0, 3.5) == pytest.approx(4.0)
    assert metrics.time_to_settle_s(t, err, 3.0, 3.0) == pytest.approx(4.0)
    assert metrics.time_to_settle_s(t, err, 20.0, 1.0) == 0.0
    assert math.isnan(metrics.time_to_settle_s(t, err, 0.1, 1.0))
    assert math.isnan(metrics.time_to_settle_s(t + 100.0, err, 1.0, 30.0))
    assert metrics.time_to_settle_s(t + 100.0, err, 1.0, 4.0) == pytest.approx(8.5)  # relative to t_s[0]


def test_min_separation_of_crossing_tracks() -> None:
    """A flies east along y = 0, B flies north along x = 0; both pass the origin at t = 5.05 s, between their
    samples (A every 1 s from 0.3, B every 0.7 s from 0): the closest approach is exactly 0 at 5.05 s."""
    ta = np.arange(0.3, 10.0, 1.0)
    pa = np.column_stack([np.zeros(ta.size), 4.0 * (ta - 5.05), np.zeros(ta.size)])
    tb = np.arange(0.0, 10.0, 0.7)
    pb = np.column_stack([3.0 * (tb - 5.05), np.zeros(tb.size), np.zeros(tb.size)])
    d, pair, t = metrics.min_separation_m({"a": (ta, pa), "b": (tb, pb)})
    assert d == pytest.approx(0.0, abs=1e-9)
    assert pair == ("a", "b")
    assert t == pytest.approx(5.05)
    # with B 10 m higher, the horizontal separation is still 0 and the 3-D one 10 m
    pb_up = pb + np.array([0.0, 0.0, -10.0])
    assert metrics.min_separation_m({"a": (ta, pa), "b": (tb, pb_up)})[0] == pytest.approx(10.0)
    assert metrics.min_separation_m({"a": (ta, pa), "b": (tb, pb_up)}, horizontal=True)[0] == pytest.approx(
        0.0
    )


def test_min_separation_pairs_and_involving() -> None:
    t = np.array([0.0, 10.0])
    tracks = {
        "master": (t, np.zeros((2, 3))),
        "f1": (t, np.array([[0.0, 50.0, 0.0], [0.0, 50.0, 0.0]])),
        "f2": (t, np.array([[0.0, 55.0, 0.0], [0.0, 60.0, 0.0]])),
        "late": (np.array([20.0, 30.0]), np.zeros((2, 3))),  # never overlaps in time
    }
    d, pair, t_min = metrics.min_separation_m(tracks)
    assert (d, pair, t_min) == (pytest.approx(5.0), ("f1", "f2"), pytest.approx(0.0))
    d, pair, _ = metrics.min_separation_m(tracks, involving="master")
    assert d == pytest.approx(50.0) and pair == ("master", "f1")
    d, pair, t_min = metrics.min_separation_m({"late": tracks["late"], "master": tracks["master"]})
    assert math.isnan(d) and pair is None and math.isnan(t_min)


@settings(max_examples=50, deadline=None)
@given(
    st.floats(-50, 50),
    st.floats(-50, 50),
    st.floats(-5, 5),
    st.floats(-5, 5),
    st.floats(0.05, 3.0),
)
def test_min_separation_is_never_above_a_dense_grid(
    x0: float, y0: float, vx: float, vy: float, dt: float
) -> None:
    """The closed-form closest approach is a lower bound of (and close to) a dense sampled minimum."""
    ta = np.arange(0.0, 20.0, dt)
    pa = np.column_stack([x0 + vx * ta, y0 + vy * np.sin(ta), np.zeros(ta.size)])
    tb = np.arange(0.0, 20.0, 0.9)
    pb = np.column_stack([np.zeros(tb.size), np.cos(tb), np.zeros(tb.size)])
    d, _, _ = metrics.min_separation_m({"a": (ta, pa), "b": (tb, pb)})
    grid = np.linspace(0.0, min(ta[-1], tb[-1]), 20001)
    ra = np.column_stack([np.interp(grid, ta, pa[:, i]) for i in range(3)])
    rb = np.column_stack([np.interp(grid, tb, pb[:, i]) for i in range(3)])
    dense = np.min(np.linalg.norm(ra - rb, axis=1))
    assert d <= dense + 1e-9
    assert dense - d < 0.05


def test_distance_phase_mask_and_track() -> None:
    mt, mp, _ = straight_master()
    ft = np.array([1.0, 2.0])
    fp = np.column_stack([5.0 * ft, [3.0, 4.0], [-20.0, -20.0]])
    assert metrics.distance_m(mt, mp, ft, fp) == pytest.approx([3.0, 4.0])
    assert metrics.phase_mask([0, 1, 2, 3], 1, 2).tolist() == [False, True, True, False]
    assert metrics.track_deg([1.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, -1.0]) == pytest.approx([0, 90, 180, 270])


def test_the_swarm_re_forms_when_its_last_follower_settles_for_good() -> None:
    """Two followers after a 5 s turn: one settles 2 s after it; the other dips into its slot for 0.5 s
    (shorter than the 1 s hold), leaves it, and settles 4 s after the turn: the swarm re-forms then."""
    t = np.round(np.arange(0.0, 30.0, 0.1), 6)
    rate = np.where((t >= 10.0) & (t <= 15.0), 0.1, 0.0)
    early = np.where(t < 17.0, 5.0, 0.2)
    late = np.where(t < 16.0, 5.0, np.where(t < 16.5, 0.2, np.where(t < 19.0, 5.0, 0.2)))
    apart = {
        name: (t, np.tile([north_m, 0.0, -20.0], (len(t), 1))) for name, north_m in (("2", 0.0), ("3", 50.0))
    }
    (turn,) = metrics.formation_turns(t, rate, {"2": (t, early), "3": (t, late)}, apart)
    assert turn["start_s"] == pytest.approx(10.0) and turn["end_s"] == pytest.approx(15.0)
    assert turn["reform_s"] == pytest.approx(9.0, abs=0.06)
    assert turn["min_separation_m"] == pytest.approx(50.0)
    never = np.where(t < 16.0, 5.0, np.where(t < 16.5, 0.2, 5.0))
    (unformed,) = metrics.formation_turns(t, rate, {"2": (t, early), "3": (t, never)}, apart)
    assert math.isnan(unformed["reform_s"])
