"""The simulated copter's heading response to tilt changes (``SIM_YAW_TILT``): an effective model fitted to
SITL's heading, not ArduCopter's yaw controller (``docs/design/simulator.md``, "Yaw")."""

from __future__ import annotations

import math

YAW_TILT_DELIVERED = 0.48
"""Fraction of the body yaw rate a tilt change asks for that the yaw axis delivers (``SIM_YAW_TILT``,
``docs/design/simulator.md``, "Yaw"). With :data:`YAW_AXIS_LAG_S` and :data:`YAW_TILT_RESTORE_PER_S`, least-squares fitted to
SITL V4.7.0-dev's heading over a zigzag corner (``tests/fixtures/corner_sitl.tlog``): 0.040° RMS. An earlier
guess from summary figures alone (all of it delivered, 0.5 s lag, pulled back at 1.5 1/s) made the heading
swing back within 2 s, where SITL's stays: 1.66° RMS off that recording."""
YAW_AXIS_LAG_S = 0.1
"""Time constant (s) with which the yaw axis delivers its share of the tilt's body yaw rate."""
YAW_TILT_RESTORE_PER_S = 0.01
"""Rate (1/s) at which the heading error of a tilt change is pulled back: next to none within a flight's
corner (SITL's stays for seconds), but it keeps the heading from drifting without bound over many loops."""


class TiltYawDisturbance:
    """The heading's departure δ from the attitude target when the tilt changes (``docs/design/simulator.md``, "Yaw"):
    the yaw axis delivers :data:`YAW_TILT_DELIVERED` of the body yaw rate ``−θ̇ sinφ`` that would hold the
    heading, with the lag :data:`YAW_AXIS_LAG_S`, and pulls δ back at :data:`YAW_TILT_RESTORE_PER_S`."""

    def __init__(self) -> None:
        self.error_rad = 0.0
        """δ (rad, clockwise)."""
        self.yaw_axis_rate_rad_s = 0.0
        """The body yaw rate the yaw axis delivers for the tilt change."""

    def reset(self) -> None:
        self.error_rad = self.yaw_axis_rate_rad_s = 0.0

    def step(self, dt_s: float, roll_rad: float, pitch_rad: float, pitch_rate_rad_s: float) -> float:
        """Advance by ``dt_s`` at the tilt (φ, θ) changing at θ̇; returns δ̇ (rad/s)."""
        r_tilt = -pitch_rate_rad_s * math.sin(roll_rad)
        r_cmd = YAW_TILT_DELIVERED * r_tilt - YAW_TILT_RESTORE_PER_S * self.error_rad
        self.yaw_axis_rate_rad_s += (r_cmd - self.yaw_axis_rate_rad_s) * min(1.0, dt_s / YAW_AXIS_LAG_S)
        error_rate = (self.yaw_axis_rate_rad_s - r_tilt) * math.cos(roll_rad) / max(math.cos(pitch_rad), 0.1)
        self.error_rad += error_rate * dt_s
        return error_rate
