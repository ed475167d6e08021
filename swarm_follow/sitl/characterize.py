"""Measure a copter's GUIDED velocity response (SITL or the embedded simulator) and fit the loop model.

:func:`velocity_step` hovers, then streams a velocity + yaw target of ``speed_m_s`` north at ``rate_hz``
(simulated time) for ``hold_s``, then stops sending and keeps recording for ``after_s``: the copter keeps the
last target until GUID_TIMEOUT (3 s) expires, then brakes. Every GLOBAL_POSITION_INT is a sample, timed by
the vehicle's own ``time_boot_ms`` (simulated seconds, valid under any ``--speedup``); the command of a
sample is the last target sent before it arrived, so the fitted delay lumps the command link, the
autopilot's shaping and the telemetry age, as :mod:`swarm_follow.design` defines it.

:func:`analyse_step` fits :func:`swarm_follow.design.fit_velocity_response` (τ, θ, K) to the commanded part
and reports the distance flown while commanded, when the copter starts braking after the last command and
when it has stopped (speed below ``stop_speed_m_s``).

:func:`corner_flight` flies the zigzag mission's corner (6 m/s on track 45°, a 1 s blend to track 135°)
with a constant yaw command and records every ATTITUDE; :func:`analyse_corner` measures the heading's
wobble and compares ATTITUDE's ``yawspeed`` (the body rate r) and the Euler rate ψ̇ from
:func:`swarm_follow.core.geo.euler_yaw_rate_rad_s` with the heading's own central difference, and how much
of the wobble is left in the heading the autopilot holds (:func:`swarm_follow.core.geo.thrust_vector_heading_rad`:
on SITL, none of it). ``--corner``
runs it; ``--tlog PATH`` also keeps the corner's ATTITUDE and GLOBAL_POSITION_INT packets as a ``.tlog``
(a few tens of kB: the fixture of ``tests/test_heading_rate.py``).

``python -m swarm_follow.sitl.characterize`` prints a line per step (τ, θ, K, distance, braking and
stopping times, peak speed): on the embedded simulator in virtual time by default, or on any vehicle with
``--connect tcp:127.0.0.1:5760 --speedup K`` (e.g. an instance of ``swarm-follow sitl``). It is the
command behind the SITL-against-simulator table in ``sitl/README.md``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarm_follow.core.geo import (
    euler_yaw_rate_rad_s,
    thrust_vector_heading_rad,
    thrust_vector_heading_rate_rad_s,
)
from swarm_follow.design import VelocityModel, fit_velocity_response

EARTH_RADIUS_M = 6378137.0


@dataclass
class StepRecord:
    """One velocity step: samples timed in the vehicle's clock (s since boot)."""

    t_s: np.ndarray
    vel_cmd_n_m_s: np.ndarray
    vel_n_m_s: np.ndarray
    north_m: np.ndarray
    step_start_s: float
    last_command_s: float
    """Vehicle time of the sample just before the last target was sent."""


async def take_off(vehicle: Any, alt_m: float, speedup: float, timeout_s: float = 60.0) -> None:
    """GUIDED, arm, take off to ``alt_m`` and wait there (``timeout_s`` simulated)."""
    await vehicle.set_mode("GUIDED")
    await vehicle.arm()
    await vehicle.takeoff(alt_m)
    await vehicle.wait_altitude(alt_m, tolerance_m=0.5, timeout_s=timeout_s / speedup)


async def velocity_step(
    vehicle: Any,
    *,
    speed_m_s: float = 4.0,
    hold_s: float = 6.0,
    before_s: float = 2.0,
    after_s: float = 8.0,
    rate_hz: float = 10.0,
    speedup: float = 1.0,
) -> StepRecord:
    """Record a north velocity step (see the module docstring). The vehicle must hover in GUIDED."""
    if not (speed_m_s > 0 and hold_s > 0 and rate_hz > 0 and speedup > 0):
        raise ValueError("speed, hold time, rate and speedup must be > 0")
    rows: list[tuple[float, float, float, float]] = []
    commanded = [0.0]
    first = vehicle.position
    if first is None:
        raise ValueError("no position yet: request telemetry and wait until ready first")
    lat0_rad = math.radians(first.lat_deg)
    yaw_rad = first.heading_rad if math.isfinite(first.heading_rad) else 0.0

    async def record() -> None:
        async for pos in vehicle.positions():
            north_m = (math.radians(pos.lat_deg) - lat0_rad) * EARTH_RADIUS_M
            rows.append((pos.time_boot_ms / 1000.0, commanded[0], pos.vel_n_m_s, north_m))

    async def wait_vehicle_time(duration_s: float) -> None:
        # The vehicle's clock, not the host's: a loaded host runs SITL slower than ``speedup``, and a
        # window measured in host time would end before the copter stopped. Bounded in host time.
        start_s = rows[-1][0] if rows else first.time_boot_ms / 1000.0
        deadline_s = time.monotonic() + 5.0 * duration_s / speedup + 5.0
        while (not rows or rows[-1][0] < start_s + duration_s) and time.monotonic() < deadline_s:
            await asyncio.sleep(0.05 / speedup)

    recorder = asyncio.create_task(record())
    try:
        vehicle.hold()
        await wait_vehicle_time(before_s)
        step_start_s = rows[-1][0] if rows else first.time_boot_ms / 1000.0
        n_sends = max(1, round(hold_s * rate_hz))
        for _ in range(n_sends):
            vehicle.send_velocity_ned(speed_m_s, 0.0, 0.0, yaw_rad)
            commanded[0] = speed_m_s
            await asyncio.sleep(1.0 / rate_hz / speedup)
        last_command_s = rows[-1][0] if rows else math.nan
        commanded[0] = 0.0  # nothing is sent any more: what the copter does now is GUID_TIMEOUT's doing
        await wait_vehicle_time(after_s)
    finally:
        recorder.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await recorder
    data = np.array(rows, dtype=float)
    _, keep = np.unique(data[:, 0], return_index=True)
    data = data[np.sort(keep)]
    return StepRecord(
        t_s=data[:, 0],
        vel_cmd_n_m_s=data[:, 1],
        vel_n_m_s=data[:, 2],
        north_m=data[:, 3],
        step_start_s=step_start_s,
        last_command_s=last_command_s - (1.0 / rate_hz),
    )


CORNER_MESSAGES = ("ATTITUDE", "GLOBAL_POSITION_INT")
"""What :func:`corner_flight` keeps in its ``.tlog``."""


def _attitude_row(msg: Any) -> tuple[float, ...]:
    """(time_boot_s, roll, pitch, yaw, rollspeed, pitchspeed, yawspeed) of an ATTITUDE message."""
    return (msg.time_boot_ms / 1000.0, msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed,
            msg.yawspeed)  # fmt: skip


async def corner_flight(
    vehicle: Any,
    *,
    speed_m_s: float = 6.0,
    leg_s: float = 10.0,
    blend_s: float = 1.0,
    after_s: float = 8.0,
    rate_hz: float = 10.0,
    speedup: float = 1.0,
    tlog_path: str | Path | None = None,
) -> np.ndarray:
    """Fly ``leg_s`` on track 45° at ``speed_m_s``, blend the velocity command to track 135° over
    ``blend_s``, fly on for ``after_s``; yaw 0 throughout. Returns every ATTITUDE from the blend's start on
    as rows (time_boot_s, roll, pitch, yaw, rollspeed, pitchspeed, yawspeed); ``tlog_path`` keeps the
    :data:`CORNER_MESSAGES` of that window. The vehicle must hover in GUIDED with telemetry requested."""
    from swarm_follow import tlog

    if not (speed_m_s > 0 and leg_s > 0 and blend_s > 0 and after_s > 0 and rate_hz > 0 and speedup > 0):
        raise ValueError("speed, times, rate and speedup must be > 0")
    rows: list[tuple[float, ...]] = []
    recording = [False]
    writer = tlog.TlogWriter(tlog_path) if tlog_path is not None else None
    stamp_us = tlog._unix_clock()

    def on_message(msg: Any) -> None:
        if not recording[0]:
            return
        if msg.get_type() == "ATTITUDE":
            rows.append(_attitude_row(msg))
        if writer is not None:
            writer.write(msg.get_msgbuf(), stamp_us())

    removers = [vehicle.link.on(name, on_message) for name in CORNER_MESSAGES]
    along = speed_m_s / math.sqrt(2.0)
    try:
        n_leg, n_blend, n_after = (max(1, round(x * rate_hz)) for x in (leg_s, blend_s, after_s))
        for k in range(n_leg + n_blend + n_after):
            blend = min(max((k - n_leg) / n_blend, 0.0), 1.0)
            recording[0] = k >= n_leg - round(rate_hz)  # from a second before the blend
            vehicle.send_velocity_ned(along * (1.0 - 2.0 * blend), along, 0.0, 0.0)
            await asyncio.sleep(1.0 / rate_hz / speedup)
        vehicle.hold()
    finally:
        for remove in removers:
            remove()
        if writer is not None:
            writer.close()
    return np.array(rows, dtype=float).reshape(-1, 7)


@dataclass(frozen=True)
class CornerAnalysis:
    """The heading at a corner flown with a constant yaw command, and how well each rate describes it."""

    roll_max_deg: float
    pitch_range_deg: float
    heading_range_deg: float
    """Peak-to-peak wobble of the heading."""
    heading_rate_peak_rad_s: float
    """Largest |ψ̇| of the heading's central difference."""
    yawspeed_error_max_rad_s: float
    """Largest |yawspeed − ψ̇| (the body rate r taken for the heading rate)."""
    euler_error_max_rad_s: float
    """Largest |ψ̇_Euler − ψ̇| (:func:`swarm_follow.core.geo.euler_yaw_rate_rad_s`)."""
    euler_error_rms_rad_s: float
    held_heading_range_deg: float
    """Peak-to-peak of the heading the autopilot holds (:func:`swarm_follow.core.geo.thrust_vector_heading_rad`)
    over the same samples: what is left of the wobble once the tilt's geometry is taken out."""
    held_rate_error_max_rad_s: float
    """Largest |ḣ from the body rates − the held heading's central difference|
    (:func:`swarm_follow.core.geo.thrust_vector_heading_rate_rad_s`)."""
    samples: int


def analyse_corner(rows: np.ndarray) -> CornerAnalysis:
    """:class:`CornerAnalysis` of ATTITUDE rows (time_boot_s, roll, pitch, yaw, p, q, r), as
    :func:`corner_flight` returns them or a ``.tlog`` holds them; repeated samples are dropped."""
    _, keep = np.unique(rows[:, 0], return_index=True)
    rows = rows[np.sort(keep)]
    if len(rows) < 3:
        raise ValueError("need at least three ATTITUDE samples")
    t_s, roll, pitch, yaw, p, q, r = rows.T
    heading = np.unwrap(yaw)
    derivative = (heading[2:] - heading[:-2]) / (t_s[2:] - t_s[:-2])
    mid = slice(1, -1)
    euler = euler_yaw_rate_rad_s(roll[mid], pitch[mid], q[mid], r[mid])
    euler_error = np.abs(euler - derivative)
    held = np.unwrap([thrust_vector_heading_rad(*a) for a in zip(roll, pitch, yaw, strict=True)])
    held_derivative = (held[2:] - held[:-2]) / (t_s[2:] - t_s[:-2])
    held_rate = np.array(
        [thrust_vector_heading_rate_rad_s(*a) for a in zip(roll, pitch, yaw, p, q, r, strict=True)]
    )
    return CornerAnalysis(
        roll_max_deg=float(np.degrees(np.max(np.abs(roll)))),
        pitch_range_deg=float(np.degrees(np.ptp(pitch))),
        heading_range_deg=float(np.degrees(np.ptp(heading))),
        heading_rate_peak_rad_s=float(np.max(np.abs(derivative))),
        yawspeed_error_max_rad_s=float(np.max(np.abs(r[mid] - derivative))),
        euler_error_max_rad_s=float(np.max(euler_error)),
        euler_error_rms_rad_s=float(np.sqrt(np.mean(euler_error**2))),
        held_heading_range_deg=float(np.degrees(np.ptp(held))),
        held_rate_error_max_rad_s=float(np.max(np.abs(held_rate[mid] - held_derivative))),
        samples=len(rows),
    )


def attitude_rows_from_tlog(path: str | Path) -> np.ndarray:
    """The ATTITUDE rows (as :func:`analyse_corner` takes them) of a ``.tlog``, parsed by pymavlink."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from swarm_follow.tlog import read_tlog

    parser = mavlink.MAVLink(None)
    rows = []
    for _time_us, packet in read_tlog(path):
        for msg in parser.parse_buffer(packet) or []:
            if msg.get_type() == "ATTITUDE":
                rows.append(_attitude_row(msg))
    return np.array(rows, dtype=float).reshape(-1, 7)


@dataclass(frozen=True)
class StepAnalysis:
    model: VelocityModel
    """τ, θ, K fitted to the commanded part (from 1 s before the step to the last command)."""
    distance_commanded_m: float
    """North distance flown from the first command to the last one (+ one period)."""
    brake_after_last_command_s: float
    """From the last command until the speed falls below 90 % of the step (GUID_TIMEOUT expiry)."""
    stop_after_last_command_s: float
    """From the last command until the speed stays below ``stop_speed_m_s``."""
    peak_speed_m_s: float


def analyse_step(record: StepRecord, speed_m_s: float = 4.0, stop_speed_m_s: float = 0.2) -> StepAnalysis:
    """Fit and summarise a :class:`StepRecord` (see the module docstring)."""
    t, u, y, north = record.t_s, record.vel_cmd_n_m_s, record.vel_n_m_s, record.north_m
    window = (t >= record.step_start_s - 1.0) & (t <= record.last_command_s)
    model = fit_velocity_response(t[window] - t[window][0], u[window], y[window])
    in_step = (t >= record.step_start_s) & (t <= record.last_command_s)
    distance_m = float(north[in_step][-1] - north[in_step][0]) if in_step.any() else math.nan
    after = t > record.last_command_s
    brake_s = stop_s = math.nan
    if after.any():
        t_after, y_after = t[after], y[after]
        below = np.nonzero(y_after < 0.9 * speed_m_s)[0]
        if below.size:
            brake_s = float(t_after[below[0]] - record.last_command_s)
        moving = np.nonzero(np.abs(y_after) >= stop_speed_m_s)[0]
        if moving.size and moving[-1] + 1 < t_after.size:
            stop_s = float(t_after[moving[-1] + 1] - record.last_command_s)
    return StepAnalysis(
        model=model,
        distance_commanded_m=distance_m,
        brake_after_last_command_s=brake_s,
        stop_after_last_command_s=stop_s,
        peak_speed_m_s=float(np.max(y)),
    )


@dataclass(frozen=True)
class ModeTimes:
    """LAND from ``alt_m`` and RTL from ``rtl_distance_m`` north (vehicle time, s, from the mode change)."""

    land_below_10_m_s: float
    """LAND: until the altitude reads below 10 m (LAND_ALT_LOW: the descent slows from WPNAV_SPEED_DN)."""
    land_touchdown_s: float
    """LAND: until the altitude reads below 0.2 m."""
    land_disarmed_s: float
    """LAND: until the HEARTBEAT says disarmed (1 Hz, so ±1 s)."""
    rtl_distance_m: float
    rtl_home_s: float
    """RTL: until within 1 m of home, horizontally."""
    rtl_disarmed_s: float


async def _wait_disarmed(
    vehicle: Any, t0_s: float, timeout_s: float, speedup: float
) -> list[tuple[float, ...]]:
    """Sample (t since t0, north m, altitude m) every 0.1 s of simulated time until disarmed."""
    first = vehicle.position
    lat0_rad = math.radians(vehicle.home.lat_deg) if vehicle.home is not None else math.radians(first.lat_deg)
    rows: list[tuple[float, ...]] = []
    while vehicle.armed:
        pos = vehicle.position
        t_s = pos.time_boot_ms / 1000.0 - t0_s
        rows.append((t_s, (math.radians(pos.lat_deg) - lat0_rad) * EARTH_RADIUS_M, pos.alt_rel_m))
        if t_s > timeout_s:
            raise TimeoutError(f"still armed {timeout_s:.0f} s after the mode change")
        await asyncio.sleep(0.1 / speedup)
    pos = vehicle.position
    rows.append((pos.time_boot_ms / 1000.0 - t0_s, math.nan, math.nan))
    return rows


def _boot_s(vehicle: Any) -> float:
    """The vehicle's clock (s since boot) from its latest position."""
    if vehicle.position is None:
        raise ValueError("no position from the vehicle")
    return float(vehicle.position.time_boot_ms) / 1000.0


def _first(rows: list[tuple[float, ...]], condition: Any) -> float:
    return next((r[0] for r in rows if condition(r)), math.nan)


async def mode_times(vehicle: Any, *, alt_m: float = 20.0, speedup: float = 1.0) -> ModeTimes:
    """Take off to ``alt_m`` and LAND; take off again, fly 4 m/s north for 10 s, hover 4 s, RTL."""
    await take_off(vehicle, alt_m, speedup)
    await asyncio.sleep(2.0 / speedup)
    t0_s = _boot_s(vehicle)
    await vehicle.land()
    land = await _wait_disarmed(vehicle, t0_s, 120.0, speedup)
    await asyncio.sleep(3.0 / speedup)
    await take_off(vehicle, alt_m, speedup)
    for _ in range(100):  # bounded: 10 s of 4 m/s north at 10 Hz
        vehicle.send_velocity_ned(4.0, 0.0, 0.0, 0.0)
        await asyncio.sleep(0.1 / speedup)
    vehicle.hold()
    await asyncio.sleep(4.0 / speedup)
    t0_s = _boot_s(vehicle)
    await vehicle.rtl()
    rtl = await _wait_disarmed(vehicle, t0_s, 200.0, speedup)
    return ModeTimes(
        land_below_10_m_s=_first(land, lambda r: r[2] < 10.0),
        land_touchdown_s=_first(land, lambda r: r[2] < 0.2),
        land_disarmed_s=land[-1][0],
        rtl_distance_m=rtl[0][1],
        rtl_home_s=_first(rtl, lambda r: abs(r[1]) < 1.0),
        rtl_disarmed_s=rtl[-1][0],
    )


async def characterize(
    connection: Any,
    speeds_m_s: list[float],
    *,
    speedup: float = 1.0,
    hold_s: float = 6.0,
    modes: bool = False,
    corner: bool = False,
    tlog_path: str | Path | None = None,
) -> tuple[list[StepAnalysis], ModeTimes | None, CornerAnalysis | None]:
    """Connect, take off to 10 m in GUIDED and fly one :func:`velocity_step` per speed; analyse each. With
    ``corner``, then fly :func:`corner_flight` (its ``.tlog`` to ``tlog_path``); with ``modes``, land and
    then measure :func:`mode_times` too."""
    from swarm_follow.mavlink.vehicle import Vehicle
    from swarm_follow.nodes.common import request_telemetry

    steps = []
    times = None
    corner_analysis = None
    async with Vehicle.connect(connection, connect_timeout_s=10.0) as vehicle:
        await request_telemetry(vehicle)
        await vehicle.wait_ready(timeout_s=120.0 / speedup + 10.0)
        await take_off(vehicle, 10.0, speedup)
        for speed_m_s in speeds_m_s:
            record = await velocity_step(vehicle, speed_m_s=speed_m_s, hold_s=hold_s, speedup=speedup)
            steps.append(analyse_step(record, speed_m_s=speed_m_s))
        if corner:
            rows = await corner_flight(vehicle, speedup=speedup, tlog_path=tlog_path)
            corner_analysis = analyse_corner(rows)
        if modes:
            await vehicle.land()
            await _wait_disarmed(vehicle, _boot_s(vehicle), 120.0, speedup)
            await asyncio.sleep(3.0 / speedup)
            times = await mode_times(vehicle, speedup=speedup)
    return steps, times, corner_analysis


async def _characterize_embedded(
    speeds_m_s: list[float], hold_s: float, modes: bool, corner: bool, tlog_path: str | None
) -> tuple[list[StepAnalysis], ModeTimes | None, CornerAnalysis | None]:
    from swarm_follow.sim.world import SimConfig, SimWorld

    world = SimWorld(SimConfig(n_vehicles=1, ready_delay_s=2.0))
    task = asyncio.create_task(world.run())
    try:
        return await characterize(
            world.connect(0), speeds_m_s, hold_s=hold_s, modes=modes, corner=corner, tlog_path=tlog_path
        )
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m swarm_follow.sitl.characterize",
        description="GUIDED velocity steps: fitted lag/delay/gain, GUID_TIMEOUT braking and stop times",
    )
    parser.add_argument("--connect", default="", help="vehicle connection string (default: the embedded sim)")
    parser.add_argument("--speedup", type=float, default=1.0, help="the vehicle's simulation speed-up")
    parser.add_argument("--speeds", default="1,4", help="step sizes, m/s, comma-separated")
    parser.add_argument("--hold", type=float, default=6.0, help="seconds each step is commanded")
    parser.add_argument("--modes", action="store_true", help="then time LAND from 20 m and RTL from ~37 m")
    parser.add_argument(
        "--corner",
        action="store_true",
        help="then fly the zigzag corner: heading wobble, yawspeed vs Euler rate",
    )
    parser.add_argument("--tlog", default=None, help="with --corner: keep the corner's ATTITUDE as a .tlog")
    args = parser.parse_args(argv)
    try:
        speeds_m_s = [float(x) for x in args.speeds.split(",")]
        if not all(math.isfinite(v) and v > 0 for v in speeds_m_s) or not (
            args.hold > 0 and args.speedup > 0
        ):
            raise ValueError("speeds, --hold and --speedup must be positive numbers")
        if args.connect:
            from swarm_follow.mavlink.connstr import parse_connection

            parse_connection(args.connect)
            steps, times, corner = asyncio.run(
                characterize(
                    args.connect,
                    speeds_m_s,
                    speedup=args.speedup,
                    hold_s=args.hold,
                    modes=args.modes,
                    corner=args.corner,
                    tlog_path=args.tlog,
                )
            )
        else:
            from swarm_follow.vtime import run_virtual

            steps, times, corner = run_virtual(
                _characterize_embedded(speeds_m_s, args.hold, args.modes, args.corner, args.tlog)
            )
    except KeyboardInterrupt:
        return 130
    except Exception as exc:  # one line, no traceback: a CLI
        print(f"error: {exc}", file=sys.stderr)
        return 2
    backend = args.connect or "embedded simulator (virtual time)"
    for speed_m_s, a in zip(speeds_m_s, steps, strict=True):
        m = a.model
        print(
            f"{backend}: {speed_m_s:g} m/s step: tau {m.tau_s:.2f} s, theta {m.delay_s:.2f} s, K {m.gain:.2f}; "
            f"{a.distance_commanded_m:.1f} m while commanded; below 90 % {a.brake_after_last_command_s:.2f} s "
            f"and stopped {a.stop_after_last_command_s:.2f} s after the last command; peak {a.peak_speed_m_s:.2f} m/s"
        )
    if times is not None:
        print(
            f"{backend}: LAND from 20 m: below 10 m after {times.land_below_10_m_s:.1f} s, touchdown "
            f"{times.land_touchdown_s:.1f} s, disarmed {times.land_disarmed_s:.1f} s; RTL from "
            f"{times.rtl_distance_m:.1f} m: home {times.rtl_home_s:.1f} s, disarmed {times.rtl_disarmed_s:.1f} s"
        )
    if corner is not None:
        c = corner
        print(
            f"{backend}: corner (roll up to {c.roll_max_deg:.1f} deg, pitch over {c.pitch_range_deg:.1f} deg): "
            f"heading wobble {c.heading_range_deg:.2f} deg peak to peak, up to {c.heading_rate_peak_rad_s:.3f} "
            f"rad/s; |yawspeed - heading rate| up to {c.yawspeed_error_max_rad_s:.3f} rad/s, Euler rate "
            f"within {c.euler_error_max_rad_s:.3f} (RMS {c.euler_error_rms_rad_s:.4f}) rad/s; the heading held "
            f"{c.held_heading_range_deg:.2f} deg peak to peak, its rate within {c.held_rate_error_max_rad_s:.3f} "
            f"rad/s; {c.samples} samples"
        )
    return 0


__all__ = [
    "CORNER_MESSAGES",
    "CornerAnalysis",
    "ModeTimes",
    "StepAnalysis",
    "StepRecord",
    "analyse_corner",
    "analyse_step",
    "attitude_rows_from_tlog",
    "characterize",
    "corner_flight",
    "main",
    "mode_times",
    "take_off",
    "velocity_step",
]

if __name__ == "__main__":
    sys.exit(main())
