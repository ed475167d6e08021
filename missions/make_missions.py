"""Generate the shipped missions of this folder, reproducibly: ``.venv/bin/python missions/make_missions.py``.

Each pilot track is defined by a few key frames (time, NED velocity, yaw) or an analytic velocity, sampled
every 0.5 s (key frames included, so the linear interpolation the loader applies reproduces the design
exactly). Every track holds zero velocity for its first 2 s and ends at zero velocity. The waypoint mission
is a 100 m square near UPV Valencia. See README.md in this folder for the formats and the missions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from swarm_follow.missions import MissionItem, write_pilot_track, write_waypoints

HERE = Path(__file__).resolve().parent
DT_S = 0.5
UPV_LAT_DEG = 39.4825
UPV_LON_DEG = -0.3465

KeyFrame = tuple[float, float, float, float, float]  # time_s, vel_n, vel_e, vel_d, yaw_deg


def _vel(speed_m_s: float, track_deg: float, vel_d_m_s: float = 0.0) -> tuple[float, float, float]:
    """NED velocity of a given horizontal speed along a compass track."""
    tr = math.radians(track_deg)
    return speed_m_s * math.cos(tr), speed_m_s * math.sin(tr), vel_d_m_s


def sample_keyframes(
    frames: Sequence[KeyFrame], dt_s: float = DT_S
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample the piecewise-linear key frames every dt_s (plus the key frame times themselves)."""
    kf = np.array(frames, dtype=float)
    t = np.union1d(np.arange(0.0, kf[-1, 0] + 1e-9, dt_s), kf[:, 0])
    vel = np.column_stack([np.interp(t, kf[:, 0], kf[:, i]) for i in (1, 2, 3)])
    yaw = np.interp(t, kf[:, 0], kf[:, 4])
    return t, vel, yaw


def legs(
    hold_s: float, segments: Sequence[tuple[float, float, float, float, float]], ramp_s: float
) -> list[KeyFrame]:
    """Key frames for: hold ``hold_s`` at zero, then segments ``(duration_s, vel_n, vel_e, vel_d, yaw_deg)``
    each reached by a linear ramp of ``ramp_s`` centred on the segment boundary, then a ramp to zero."""
    frames: list[KeyFrame] = [(0.0, 0, 0, 0, segments[0][4]), (hold_s, 0, 0, 0, segments[0][4])]
    t = hold_s + ramp_s / 2
    prev = (0.0, 0.0, 0.0, segments[0][4])
    for dur, vn, ve, vd, yaw in segments:
        frames.append((t - ramp_s / 2, *prev))
        frames.append((t + ramp_s / 2, vn, ve, vd, yaw))
        prev = (vn, ve, vd, yaw)
        t += dur
    frames.append((t - ramp_s / 2, *prev))
    frames.append((t + ramp_s / 2, 0, 0, 0, prev[3]))
    frames.append((t + ramp_s / 2 + 2.0, 0, 0, 0, prev[3]))
    # drop duplicate times (a segment boundary with an identical command)
    out: list[KeyFrame] = []
    for f in frames:
        if out and abs(f[0] - out[-1][0]) < 1e-9:
            out[-1] = f
        else:
            out.append(f)
    return out


def upv_followme() -> list[KeyFrame]:
    """The thesis-like flight: ~100 s at 5 m/s, heading constant (north), track changes at 43 s and 80 s."""
    return [
        (0.0, 0, 0, 0, 0),
        (2.0, 0, 0, 0, 0),
        (4.0, *_vel(5, 0), 0),  # 2.5 m/s² to 5 m/s north
        (42.0, *_vel(5, 0), 0),
        (44.0, *_vel(5, 100), 0),  # turn to east-south-east, centred on t = 43 s, heading unchanged
        (79.0, *_vel(5, 100), 0),
        (81.0, *_vel(5, 215), 0),  # back towards the start (south-west), centred on t = 80 s
        (100.0, *_vel(5, 215), 0),
        (102.0, 0, 0, 0, 0),
        (104.0, 0, 0, 0, 0),
    ]


def square() -> list[KeyFrame]:
    """A 100 m square at 5 m/s with constant heading, stopping at each corner (2 s ramps)."""
    frames: list[KeyFrame] = [(0.0, 0, 0, 0, 0), (2.0, 0, 0, 0, 0)]
    t = 2.0
    for track in (0, 90, 180, 270):
        v = _vel(5, track)
        frames += [(t + 2.0, *v, 0), (t + 20.0, *v, 0), (t + 22.0, 0, 0, 0, 0)]
        t += 22.0
    frames.append((t + 2.0, 0, 0, 0, 0))
    return frames


def figure_eight() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A lemniscate of Gerono, 80 m × 40 m, one lap (peak 5.9 m/s), constant heading, closing on itself.

    Position ``n = A·sin(ω·s)``, ``e = (A/2)·sin(2ω·s)`` with ``ω = 2π/60 s`` along a warped time ``s(t)``
    whose rate eases from 0 to 1 over 3 s at each end (smooth step), so the path is exact and the
    velocity ``ds/dt · ∂p/∂s`` starts and ends at zero.
    """
    a_m, lap_s, hold_s, ease_s = 40.0, 60.0, 2.0, 3.0
    w = 2 * math.pi / lap_s
    fly_s = lap_s + ease_s  # each smooth-step ramp of length ease_s loses ease_s / 2 of warped time
    fine = np.arange(0.0, fly_s + 1e-9, 0.001)
    ramp = np.clip(np.minimum(fine, fly_s - fine) / ease_s, 0.0, 1.0)
    rate = ramp * ramp * (3 - 2 * ramp)
    s_fine = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(fine))])
    t = np.arange(0.0, hold_s + fly_s + 2.0 + 1e-9, DT_S)
    tau = np.clip(t - hold_s, 0.0, fly_s)
    s = np.interp(tau, fine, s_fine)
    sdot = np.interp(tau, fine, rate) * ((t > hold_s) & (t < hold_s + fly_s))
    vn = a_m * w * np.cos(w * s) * sdot
    ve = a_m * w * np.cos(2 * w * s) * sdot
    vel = np.column_stack([vn, ve, np.zeros_like(t)])
    return t, vel, np.zeros_like(t)


def rotation() -> list[KeyFrame]:
    """Heading rotation: hover and turn 360° at 15 °/s, fly north at 4 m/s while turning another 360° at
    10 °/s, stop and turn back 90° at 15 °/s. Yaw is written unwrapped (0 → 360 → 720 → 630)."""
    return [
        (0.0, 0, 0, 0, 0),
        (2.0, 0, 0, 0, 0),
        (26.0, 0, 0, 0, 360),  # 360° in 24 s while hovering
        (28.0, *_vel(4, 0), 380),  # accelerate north, keep turning at 10 °/s
        (62.0, *_vel(4, 0), 720),
        (64.0, 0, 0, 0, 720),
        (70.0, 0, 0, 0, 630),  # turn back 90° at 15 °/s
        (72.0, 0, 0, 0, 630),
    ]


def aggressive() -> list[KeyFrame]:
    """Near the copter's limits: 12 m/s legs with abrupt (0.5 s) reversals, climbs and descents at 2 m/s."""
    ramp = 0.5
    return legs(
        2.0,
        [
            (8.0, *_vel(12, 0), 0),
            (8.0, *_vel(12, 180), 0),
            (6.0, *_vel(10, 90), 0),
            (6.0, *_vel(10, 270), 0),
            (6.0, *_vel(11, 45, -2.0), 0),
            (6.0, *_vel(11, 225, 2.0), 0),
            (5.0, *_vel(12, 135), 0),
            (5.0, *_vel(12, 315), 0),
        ],
        ramp,
    )


def zigzag() -> list[KeyFrame]:
    """The SITL reference flight (sitl/README.md): 90 s zigzag at 6 m/s, constant heading; six 15 s legs alternating
    between tracks 45° and 135° (net travel east), 1 s blends at the corners."""
    segs = [(15.0, *_vel(6, 45 if i % 2 == 0 else 135), 0.0) for i in range(6)]
    return legs(2.0, segs, 1.0)


def upv_square() -> list[MissionItem]:
    """AUTO mission near UPV Valencia: take off to 20 m, a 100 m square (frame 3, relative alt), RTL."""
    dlat = 100.0 / 111_320.0
    dlon = 100.0 / (111_320.0 * math.cos(math.radians(UPV_LAT_DEG)))
    home = MissionItem(0, 0, 16, 0, 0, 0, 0, UPV_LAT_DEG, UPV_LON_DEG, 0.0, 1, 1)
    items = [home, MissionItem(1, 3, 22, 0, 0, 0, 0, 0.0, 0.0, 20.0)]
    corners = [(dlat, 0.0), (dlat, dlon), (0.0, dlon), (0.0, 0.0)]
    for i, (la, lo) in enumerate(corners, start=2):
        items.append(MissionItem(i, 3, 16, 0, 0, 0, 0, UPV_LAT_DEG + la, UPV_LON_DEG + lo, 20.0))
    items.append(MissionItem(len(items), 3, 20, 0, 0, 0, 0, 0.0, 0.0, 0.0))
    return items


def main() -> None:
    tracks = {
        "upv_followme": (sample_keyframes(upv_followme()), upv_followme.__doc__),
        "square": (sample_keyframes(square()), square.__doc__),
        "figure_eight": (figure_eight(), figure_eight.__doc__),
        "rotation": (sample_keyframes(rotation()), rotation.__doc__),
        "aggressive": (sample_keyframes(aggressive()), aggressive.__doc__),
        "zigzag": (sample_keyframes(zigzag()), zigzag.__doc__),
    }
    for name, ((t, vel, yaw), doc) in tracks.items():
        comments = [line.strip() for line in (doc or "").strip().splitlines()]
        comments += ["Generated by missions/make_missions.py; linear interpolation between rows."]
        write_pilot_track(HERE / f"{name}.csv", t, vel, yaw, comments)
        print(f"{name}.csv: {len(t)} rows, {t[-1]:.1f} s")
    write_waypoints(HERE / "upv_square.waypoints", upv_square())
    print("upv_square.waypoints")


if __name__ == "__main__":
    main()
