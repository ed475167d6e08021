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
        # attitude that produces the horizontal thrust acceleration
        yaw_rad = self.yaw_rad
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        a_fwd = c * acc_thrust[0] + s * acc_thrust[1]
        a_right = -s * acc_thrust[0] + c * acc_thrust[1]
        g_eff = max(GRAVITY_M_S2 - acc_thrust[2], 1.0)
        pitch_rad = -math.atan2(a_fwd, g_eff)
        self.pitch_rad = pitch_rad
        self.roll_rad = math.atan2(a_right * math.cos(pitch_rad), g_eff)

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
        # the tilt's rates, and the heading's departure from its target that they cause (tilt_yaw)
        roll, pitch = self.roll_rad, self.pitch_rad
        roll_rate = (roll - self._last_tilt_rad[0]) / dt_s
        pitch_rate = (pitch - self._last_tilt_rad[1]) / dt_s
        self._last_tilt_rad = (roll, pitch)
        error_rate = 0.0
        if int(params["SIM_YAW_TILT"]):
            error_rate = self._tilt_yaw.step(dt_s, roll, pitch, pitch_rate)
        else:
            self._tilt_yaw.reset()
        self.yaw_rad = wrap_pi(self._yaw_target_rad + self._tilt_yaw.error_rad)
        self.yaw_rate_rad_s = delta / dt_s + error_rate
        self.body_rates_rad_s = body_rates_rad_s(roll, pitch, roll_rate, pitch_rate, self.yaw_rate_rad_s)

    def attitude_rates_rad_s(self) -> tuple[float, float, float]:
        """ATTITUDE's (rollspeed, pitchspeed, yawspeed): the body rates (p, q, r), or (0, 0, ψ̇) with
        ``SIM_BODY_RATES 0`` (the simulator's old idealisation, which a heading-rate reader cannot tell
        from ψ̇)."""
        if int(self.params["SIM_BODY_RATES"]):
            return self.body_rates_rad_s
        return (0.0, 0.0, self.yaw_rate_rad_s)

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
        self.yaw_rate_rad_s = 0.0
        self.body_rates_rad_s = (0.0, 0.0, 0.0)
        self._yaw_target_rad = self.yaw_rad
        self._tilt_yaw.reset()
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
