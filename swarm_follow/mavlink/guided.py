"""GUIDED targets of the Vehicle API: SET_POSITION_TARGET_GLOBAL_INT with velocity, velocity and
acceleration, or position (and always a yaw), and the flights built on them (``goto``, ``hold``)."""

from __future__ import annotations

import asyncio
import contextlib
import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_follow.mavlink.errors import VehicleError, VehicleTimeout
from swarm_follow.mavlink.telemetry import Position, VehicleTelemetry

TYPE_MASK_VELOCITY_YAW = 0x09C7
"""SET_POSITION_TARGET type_mask: use velocity and yaw (ignore position, acceleration, yaw rate)."""
TYPE_MASK_VELOCITY_ACCEL_YAW = 0x0807
"""SET_POSITION_TARGET type_mask: use velocity, acceleration and yaw (ignore position, yaw rate); ArduCopter
flies it as a velocity + acceleration target (GUIDED ``set_velaccel``), with the same GUID_TIMEOUT."""
TYPE_MASK_POSITION_YAW = 0x09F8
"""SET_POSITION_TARGET type_mask: use position and yaw (ignore velocity, acceleration, yaw rate)."""
_EARTH_RADIUS_M = 6378137.0


def check_finite(**values: float) -> None:
    bad = {k: v for k, v in values.items() if not math.isfinite(v)}
    if bad:
        raise ValueError(f"non-finite value(s) refused: {', '.join(f'{k}={v!r}' for k, v in bad.items())}")


def horizontal_distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Flat-earth (equirectangular) distance, ample for arrival checks within a few km."""
    lat_mid_rad = math.radians(0.5 * (lat1_deg + lat2_deg))
    north_m = math.radians(lat2_deg - lat1_deg) * _EARTH_RADIUS_M
    east_m = math.radians(lon2_deg - lon1_deg) * _EARTH_RADIUS_M * math.cos(lat_mid_rad)
    return math.hypot(north_m, east_m)


class GuidedTargets(VehicleTelemetry):
    """The guided-target senders and ``goto``/``hold`` (the base of
    :class:`~swarm_follow.mavlink.vehicle.Vehicle`)."""

    def _send_target(
        self,
        type_mask: int,
        yaw_rad: float,
        *,
        lat_int: int = 0,
        lon_int: int = 0,
        alt: float = 0.0,
        vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
        acc: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        """One SET_POSITION_TARGET_GLOBAL_INT in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT (the yaw rate is unused)."""
        self.link.send_message(
            "SET_POSITION_TARGET_GLOBAL_INT",
            time_boot_ms=self.link.time_boot_ms,
            coordinate_frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            type_mask=type_mask,
            lat_int=lat_int, lon_int=lon_int, alt=alt,
            vx=vel[0], vy=vel[1], vz=vel[2],
            afx=acc[0], afy=acc[1], afz=acc[2],
            yaw=yaw_rad, yaw_rate=0.0,
        )  # fmt: skip

    def send_velocity_ned(self, vel_n_m_s: float, vel_e_m_s: float, vel_d_m_s: float, yaw_rad: float) -> None:
        """Velocity (earth NED, m/s) + yaw (rad) target, type_mask 0x09C7. Non-finite input: ``ValueError``."""
        check_finite(vel_n_m_s=vel_n_m_s, vel_e_m_s=vel_e_m_s, vel_d_m_s=vel_d_m_s, yaw_rad=yaw_rad)
        self._send_target(TYPE_MASK_VELOCITY_YAW, yaw_rad, vel=(vel_n_m_s, vel_e_m_s, vel_d_m_s))

    def send_velocity_accel_ned(
        self,
        vel_n_m_s: float,
        vel_e_m_s: float,
        vel_d_m_s: float,
        acc_n_m_s2: float,
        acc_e_m_s2: float,
        acc_d_m_s2: float,
        yaw_rad: float,
    ) -> None:
        """Velocity (m/s) + acceleration (m/s², earth NED) + yaw (rad) target, type_mask 0x0807.

        The acceleration is the feed-forward of ArduCopter's position controller. Non-finite input:
        ``ValueError``."""
        check_finite(
            vel_n_m_s=vel_n_m_s, vel_e_m_s=vel_e_m_s, vel_d_m_s=vel_d_m_s,
            acc_n_m_s2=acc_n_m_s2, acc_e_m_s2=acc_e_m_s2, acc_d_m_s2=acc_d_m_s2, yaw_rad=yaw_rad,
        )  # fmt: skip
        self._send_target(
            TYPE_MASK_VELOCITY_ACCEL_YAW,
            yaw_rad,
            vel=(vel_n_m_s, vel_e_m_s, vel_d_m_s),
            acc=(acc_n_m_s2, acc_e_m_s2, acc_d_m_s2),
        )

    def send_position(self, lat_deg: float, lon_deg: float, alt_rel_m: float, yaw_rad: float) -> None:
        """Position (altitude above home) + yaw target, type_mask 0x09F8. Bad input: ``ValueError``."""
        check_finite(lat_deg=lat_deg, lon_deg=lon_deg, alt_rel_m=alt_rel_m, yaw_rad=yaw_rad)
        if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0):
            raise ValueError(f"latitude/longitude out of range: {lat_deg}, {lon_deg}")
        self._send_target(
            TYPE_MASK_POSITION_YAW,
            yaw_rad,
            lat_int=round(lat_deg * 1e7),
            lon_int=round(lon_deg * 1e7),
            alt=alt_rel_m,
        )

    def _current_heading_rad(self) -> float:
        pos = self.position
        if pos is not None and math.isfinite(pos.heading_rad):
            return pos.heading_rad
        att = self.link.last("ATTITUDE")
        return float(att.yaw) % (2 * math.pi) if att is not None else 0.0

    async def goto(
        self,
        lat_deg: float,
        lon_deg: float,
        alt_rel_m: float,
        yaw_rad: float | None = None,
        *,
        acceptance_radius_m: float = 1.0,
        timeout_s: float = 120.0,
    ) -> Position:
        """Fly to a position (GUIDED) and wait until within ``acceptance_radius_m`` (3-D); returns the sample.

        ``yaw_rad`` ``None`` keeps the current heading. The target is re-sent every second.
        """
        yaw = self._current_heading_rad() if yaw_rad is None else yaw_rad
        self.send_position(lat_deg, lon_deg, alt_rel_m, yaw)
        loop = asyncio.get_running_loop()
        next_send_s = loop.time() + 1.0
        try:
            async with asyncio.timeout(timeout_s), contextlib.aclosing(self.positions()) as positions:
                async for pos in positions:
                    error_m = math.hypot(
                        horizontal_distance_m(pos.lat_deg, pos.lon_deg, lat_deg, lon_deg),
                        pos.alt_rel_m - alt_rel_m,
                    )
                    if error_m <= acceptance_radius_m:
                        return pos
                    if loop.time() >= next_send_s:
                        next_send_s = loop.time() + 1.0
                        self.send_position(lat_deg, lon_deg, alt_rel_m, yaw)
        except TimeoutError:
            pass
        raise VehicleTimeout(
            f"goto {lat_deg:.7f}, {lon_deg:.7f}, {alt_rel_m:g} m not reached within {timeout_s:g} s"
        )

    def hold(self) -> None:
        """Hold the current position and heading with a GUIDED position target (never times out)."""
        pos = self.position
        if pos is None:
            raise VehicleError("hold: no position known yet")
        self.send_position(pos.lat_deg, pos.lon_deg, pos.alt_rel_m, self._current_heading_rad())
