"""The simulated copter's airframe: thrust lag, drag, the attitude that tilts the thrust, the heading's
response to tilt changes, the battery, GPS noise and gusts (``docs/design/simulator.md``, "Dynamics")."""

from __future__ import annotations

import math

from swarm_follow.core.geo import body_rates_rad_s
from swarm_follow.sim.follow import wrap_pi
from swarm_follow.sim.state import CopterMode, CopterState

GRAVITY_M_S2 = 9.80665
DRAG_MOMENTUM_PER_S = 0.241
"""Linear (rotor momentum) drag, m/s² per m/s of airspeed: SITL's default multicopter frame at hover."""
DRAG_QUADRATIC_PER_M = 0.0321
"""Quadratic (body) drag, m/s² per (m/s)²: fitted to the top speed of SITL's default frame, 10.0–10.1 m/s at ANGLE_MAX
30° (``docs/design/simulator.md``, "Drag")."""
_THRUST_LAG_Z_S = 0.05


def attitude_from_thrust_vector(
    acc_n_m_s2: float, acc_e_m_s2: float, g_eff_m_s2: float, heading_rad: float
) -> tuple[float, float, float]:
    """ZYX Euler (roll, pitch, yaw) of the attitude ArduCopter builds from a thrust vector and a heading h:
    the tilt that carries the vertical onto the thrust, after a turn h about the vertical
    (``AC_AttitudeControl::attitude_from_thrust_vector``; "The heading a copter holds" in
    :mod:`swarm_follow.core.geo`). The thrust accelerates the copter by (``acc_n``, ``acc_e``) horizontally
    and holds ``g_eff`` = g − acc_down against gravity; its body z axis then points along
    (−acc_n, −acc_e, g_eff). The yaw equals h only when the copter is level or tilted about one axis."""
    norm = math.sqrt(acc_n_m_s2 * acc_n_m_s2 + acc_e_m_s2 * acc_e_m_s2 + g_eff_m_s2 * g_eff_m_s2)
    bx, by, bz = -acc_n_m_s2 / norm, -acc_e_m_s2 / norm, g_eff_m_s2 / norm
    # Rodrigues' rotation of e3 onto b, without its 0/0 when level: (1 − cos α)/sin²α = 1/(1 + cos α)
    k = 1.0 / (1.0 + bz)
    t00, t01, t11 = 1.0 - bx * bx * k, -bx * by * k, 1.0 - by * by * k
    ch, sh = math.cos(heading_rad), math.sin(heading_rad)
    r00, r10 = t00 * ch + t01 * sh, t01 * ch + t11 * sh
    r20, r21 = -bx * ch - by * sh, bx * sh - by * ch
    return math.atan2(r21, bz), -math.asin(max(-1.0, min(1.0, r20))), math.atan2(r10, r00)


class Airframe(CopterState):
    """The copter's physics and sensors, below its position controller."""

    def _fly(self, dt_s: float, a_cmd_n: float, a_cmd_e: float, a_cmd_d: float) -> None:
        """The airframe's answer to the position controller's acceleration command: the thrust follows it with
        the attitude (and thrust) lag, drag acts on the air-relative velocity, and the tilt is what produces the
        horizontal thrust acceleration (``docs/design/simulator.md``, "Dynamics")."""
        params = self.params
        pos, vel, acc_thrust = self.pos, self.vel, self.acc_thrust
        tau_h = max(params["ATC_INPUT_TC"], 0.01)
        alpha_h = min(1.0, dt_s / tau_h)
        alpha_z = min(1.0, dt_s / _THRUST_LAG_Z_S)
        acc_thrust[0] += (a_cmd_n - acc_thrust[0]) * alpha_h
        acc_thrust[1] += (a_cmd_e - acc_thrust[1]) * alpha_h
        acc_thrust[2] += (a_cmd_d - acc_thrust[2]) * alpha_z
        # air-relative quadratic drag; the thrust term above compensates through the loops
        wind, gust = self.wind_ned_m_s, self._gust
        rel_n = vel[0] - (wind[0] + gust[0])
        rel_e = vel[1] - (wind[1] + gust[1])
        rel_d = vel[2] - (wind[2] + gust[2])
        rel_speed = math.sqrt(rel_n**2 + rel_e**2 + rel_d**2)
        k_quad, k_lin = DRAG_QUADRATIC_PER_M, DRAG_MOMENTUM_PER_S
        acc = acc_thrust[0] - (k_quad * rel_speed + k_lin) * rel_n
        pos[0] += vel[0] * dt_s + 0.5 * acc * dt_s * dt_s
        vel[0] += acc * dt_s
        acc = acc_thrust[1] - (k_quad * rel_speed + k_lin) * rel_e
        pos[1] += vel[1] * dt_s + 0.5 * acc * dt_s * dt_s
        vel[1] += acc * dt_s
        acc = acc_thrust[2] - k_quad * rel_speed * rel_d
        pos[2] += vel[2] * dt_s + 0.5 * acc * dt_s * dt_s
        vel[2] += acc * dt_s

    def _update_yaw(self, dt_s: float) -> None:
        y = self._yaw
        params = self.params
        slew = math.radians(max(params["ATC_SLEW_YAW"], 100.0) / 100.0)
        if y.mode == "rate":
            rate = max(-slew, min(slew, y.rate_rad_s))
            self._yaw_cmd_rad = wrap_pi(self._yaw_cmd_rad + rate * dt_s)
        else:
            if y.mode == "look_ahead":
                sp = math.hypot(self._traj_vel[0], self._traj_vel[1])
                if sp > 1.0:
                    y.target_rad = math.atan2(self._traj_vel[1], self._traj_vel[0])
            elif y.mode == "hold":
                y.target_rad = self._yaw_cmd_rad
            if self.mode == CopterMode.AUTO and int(params["WP_YAW_BEHAVIOR"]) != 0:
                sp = math.hypot(self._traj_vel[0], self._traj_vel[1])
                if sp > 1.0:
                    y.target_rad = math.atan2(self._traj_vel[1], self._traj_vel[0])
            err = wrap_pi(y.target_rad - self._yaw_cmd_rad)
            self._yaw_cmd_rad = wrap_pi(self._yaw_cmd_rad + max(-slew * dt_s, min(slew * dt_s, err)))
        tau = max(params["ATC_INPUT_TC"], 0.01)
        delta = wrap_pi(self._yaw_cmd_rad - self._yaw_target_rad) * min(1.0, dt_s / tau)
        self._yaw_target_rad = wrap_pi(self._yaw_target_rad + delta)
        # the attitude that tilts the thrust onto the horizontal thrust acceleration, at the heading held
        heading_rad = self._yaw_target_rad
        acc_thrust = self.acc_thrust
        g_eff = max(GRAVITY_M_S2 - acc_thrust[2], 1.0)
        if int(params["SIM_YAW_TILT"]):
            roll, pitch, yaw = attitude_from_thrust_vector(acc_thrust[0], acc_thrust[1], g_eff, heading_rad)
        else:
            c, s = math.cos(heading_rad), math.sin(heading_rad)
            a_fwd = c * acc_thrust[0] + s * acc_thrust[1]
            a_right = -s * acc_thrust[0] + c * acc_thrust[1]
            pitch = -math.atan2(a_fwd, g_eff)
            roll = math.atan2(a_right * math.cos(pitch), g_eff)
            yaw = heading_rad
        roll_rate = (roll - self._last_tilt_rad[0]) / dt_s
        pitch_rate = (pitch - self._last_tilt_rad[1]) / dt_s
        self._last_tilt_rad = (roll, pitch)
        self.yaw_rate_rad_s = wrap_pi(yaw - self.yaw_rad) / dt_s
        self.heading_rate_rad_s = delta / dt_s
        self.roll_rad, self.pitch_rad, self.yaw_rad = roll, pitch, yaw
        self.body_rates_rad_s = body_rates_rad_s(roll, pitch, roll_rate, pitch_rate, self.yaw_rate_rad_s)

    def attitude_rates_rad_s(self) -> tuple[float, float, float]:
        """ATTITUDE's (rollspeed, pitchspeed, yawspeed): the body rates (p, q, r), or (0, 0, ḣ) with
        ``SIM_BODY_RATES 0``: an idealisation in which yawspeed is exactly the rate of the heading held, so a
        reader of that heading gets its rate without the per-step differences behind the body rates."""
        if int(self.params["SIM_BODY_RATES"]):
            return self.body_rates_rad_s
        return (0.0, 0.0, self.heading_rate_rad_s)

    def _step_disarmed(self, dt_s: float) -> None:
        if self.pos[2] < 0.0 or self.vel[2] != 0.0:  # falling after a disarm in the air
            self.vel[2] += GRAVITY_M_S2 * dt_s
            for i in range(3):
                self.pos[i] += self.vel[i] * dt_s
            if self.pos[2] >= 0.0:
                self.pos[2] = 0.0
                self.vel = [0.0, 0.0, 0.0]
                self.landed = True
        else:
            self.vel = [0.0, 0.0, 0.0]
            self.landed = True
        self.acc_thrust = [0.0, 0.0, 0.0]
        self.roll_rad = self.pitch_rad = 0.0
        self._last_tilt_rad = (0.0, 0.0)
        self.yaw_rate_rad_s = self.heading_rate_rad_s = 0.0
        self.body_rates_rad_s = (0.0, 0.0, 0.0)
        self._yaw_target_rad = self.yaw_rad
        self._update_battery(dt_s, flying=False)

    def _update_noise(self, dt_s: float) -> None:
        if self.gps_noise_m > 0.0:
            # first-order Gauss-Markov GPS error, correlation time 5 s, stationary std gps_noise_m
            self._gauss_markov(self._gps_err, dt_s, 5.0, self.gps_noise_m, 0.5)
        if self.wind_gust_m_s > 0.0:
            self._gauss_markov(self._gust, dt_s, 3.0, self.wind_gust_m_s, 0.3)

    def _gauss_markov(
        self, state: list[float], dt_s: float, tau_s: float, std: float, down_scale: float
    ) -> None:
        """Advance a first-order Gauss-Markov process (NED, in place) of correlation time ``tau_s`` and
        stationary std ``std`` (``down_scale`` of it along the vertical)."""
        alpha = math.exp(-dt_s / tau_s)
        sigma = std * math.sqrt(1.0 - alpha * alpha)
        noise = self.rng.normal(0.0, sigma, 3)
        for i in range(3):
            state[i] = alpha * state[i] + float(noise[i]) * (down_scale if i == 2 else 1.0)

    def _update_battery(self, dt_s: float, flying: bool) -> None:
        self.current_a = 15.0 if (flying and not self.landed) else (2.0 if self.armed else 0.5)
        capacity_ah = 3.3
        self.battery_remaining_pct = max(
            0.0, self.battery_remaining_pct - self.current_a * dt_s / 3600.0 / capacity_ah * 100
        )

    @property
    def battery_voltage_v(self) -> float:
        return 12.6 - 2.0 * (1.0 - self.battery_remaining_pct / 100.0) - 0.02 * self.current_a
