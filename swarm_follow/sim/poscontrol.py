"""The simulated copter's position controller (ArduCopter's ``AC_PosControl``): the jerk- and
acceleration-limited shaping of the trajectory towards a mode's targets, and the position and velocity loops
that turn it into an acceleration command for the airframe (``docs/design/simulator.md``, "Dynamics")."""

from __future__ import annotations

import math

from swarm_follow.core.shaping import sqrt_controller
from swarm_follow.core.shaping import sqrt_controller_2d as _sqrt_controller_2d
from swarm_follow.sim.airframe import GRAVITY_M_S2, Airframe
from swarm_follow.sim.state import CopterMode, ModeTargets


def _limit_2d(n: float, e: float, limit: float) -> tuple[float, float]:
    length = math.hypot(n, e)
    if limit >= 0.0 and length > limit > 0.0:
        s = limit / length
        return n * s, e * s
    if limit == 0.0:
        return 0.0, 0.0
    return n, e


class PositionControl(Airframe):
    """Trajectory shaping and the position/velocity loops, over the airframe."""

    def _stopping_point(self) -> tuple[float, float, float]:
        """Where the vehicle would stop braking at the shaper's limits (ArduPilot's ``get_stopping_point``)."""
        accel = max(self._p("WPNAV_ACCEL") / 100.0, 0.5)
        sp = math.hypot(self.vel[0], self.vel[1])
        if sp > 0.01:
            dist = sp * sp / (2.0 * accel) + sp * 0.5
            north = self.pos[0] + self.vel[0] / sp * dist
            east = self.pos[1] + self.vel[1] / sp * dist
        else:
            north, east = self.pos[0], self.pos[1]
        accel_z = max(self._p("WPNAV_ACCEL_Z") / 100.0, 0.5)
        vz = self.vel[2]
        down = self.pos[2] + math.copysign(vz * vz / (2.0 * accel_z), vz)
        return north, east, min(down, 0.0)

    def _reset_trajectory(self) -> None:
        self._traj_pos = list(self.pos)
        self._traj_vel = list(self.vel)
        self._traj_acc = list(self.acc_thrust)

    def _set_trajectory(self, pos: list[float], vel: list[float], acc: list[float]) -> None:
        """AC_PosControl's ``set_pos_vel_accel``: the trajectory is these targets as they are, not shaped
        towards them (AC_WPNav hands its S-curve's position, velocity and acceleration over this way; the
        shaper's step that follows only carries them on along the same curve)."""
        self._traj_pos[:] = pos
        self._traj_vel[:] = vel
        self._traj_acc[:] = acc

    def _nav_speed_m_s(self) -> float:
        if self.speed_override_m_s is not None:
            return self.speed_override_m_s
        return self._p("WPNAV_SPEED") / 100.0

    def change_speed(self, speed_m_s: float) -> bool:
        """MAV_CMD_DO_CHANGE_SPEED: new horizontal navigation speed (m/s); -1 or 0 → back to WPNAV_SPEED."""
        if not math.isfinite(speed_m_s):
            return False
        self.speed_override_m_s = speed_m_s if speed_m_s > 0 else None
        return True

    def _shape(self, dt_s: float, targets: ModeTargets) -> None:
        pos_in, vel_in, acc_in, (speed_h, speed_up, speed_dn) = targets
        p, v, a = self._traj_pos, self._traj_vel, self._traj_acc
        params = self.params
        accel_h = max(params["WPNAV_ACCEL"] / 100.0, 0.1)
        accel_z = max(params["WPNAV_ACCEL_Z"] / 100.0, 0.1)
        jerk_h = max(params["PSC_JERK_XY"], 0.1)
        jerk_z = max(params["PSC_JERK_Z"], 0.1)
        vn, ve, vd = vel_in
        if pos_in is not None:
            if math.isfinite(pos_in[0]):
                cn, ce = _sqrt_controller_2d(
                    pos_in[0] - p[0], pos_in[1] - p[1], 0.5 * jerk_h / accel_h, 0.5 * accel_h, dt_s
                )
                cn, ce = _limit_2d(cn, ce, speed_h)
                vn, ve = vn + cn, ve + ce
            cd = sqrt_controller(pos_in[2] - p[2], 0.5 * jerk_z / accel_z, 0.5 * accel_z, dt_s)
            cd = max(-speed_up, min(speed_dn, cd))
            vd += cd
        # horizontal: shape_vel_accel_xy
        tn, te = _sqrt_controller_2d(vn - v[0], ve - v[1], jerk_h / accel_h, jerk_h, dt_s)
        tn, te = _limit_2d(tn, te, accel_h)
        tn, te = tn + acc_in[0], te + acc_in[1]
        dn, de = _limit_2d(tn - a[0], te - a[1], jerk_h * dt_s)
        a[0] += dn
        a[1] += de
        # while the vehicle is tilt-limited, the trajectory must not run away from it (AP_Math/control.cpp
        # update_pos_vel_accel_xy): no position step that grows the position error along the limit, and no
        # velocity step component that grows the velocity error along it
        dp_n = v[0] * dt_s + 0.5 * a[0] * dt_s * dt_s
        dp_e = v[1] * dt_s + 0.5 * a[1] * dt_s * dt_s
        dv_n, dv_e = a[0] * dt_s, a[1] * dt_s
        ln, le = self._limit_h
        if ln or le:
            if dp_n * ln + dp_e * le > 0.0 and self._pos_err_h[0] * ln + self._pos_err_h[1] * le > 0.0:
                dp_n = dp_e = 0.0
            norm = math.hypot(ln, le)
            un, ue = ln / norm, le / norm
            dot_delta = dv_n * un + dv_e * ue
            if self._vel_err_h[0] * un + self._vel_err_h[1] * ue > 0.0 and dot_delta > 0.0:
                dv_n, dv_e = dv_n - un * dot_delta, dv_e - ue * dot_delta
        p[0] += dp_n
        v[0] += dv_n
        p[1] += dp_e
        v[1] += dv_e
        # vertical: shape_vel_accel
        td = sqrt_controller(vd - v[2], jerk_z / accel_z, jerk_z, dt_s)
        td = max(-accel_z, min(accel_z, td)) + acc_in[2]
        a[2] += max(-jerk_z * dt_s, min(jerk_z * dt_s, td - a[2]))
        p[2] += v[2] * dt_s + 0.5 * a[2] * dt_s * dt_s
        v[2] += a[2] * dt_s
        if p[2] > 0.0 and (self.mode in (CopterMode.LAND, CopterMode.RTL, CopterMode.AUTO) or v[2] > 0):
            # never plan below the ground: the land detector takes over there
            p[2] = 0.0
            v[2] = min(v[2], 0.5)
            a[2] = min(a[2], 0.0)

    def _track(self, dt_s: float) -> None:
        # unrolled scalar form of the per-axis loops (same operations in the same order: bit-identical)
        params = self.params
        p_t, v_t, a_t = self._traj_pos, self._traj_vel, self._traj_acc
        pos, vel, vel_i = self.pos, self.vel, self._vel_i
        kp_pos = params["PSC_POSXY_P"]
        velocity_control = self.mode == CopterMode.GUIDED and self._guided.submode in ("velaccel", "accel")
        if velocity_control and int(params["GUID_OPTIONS"]) & 16:
            kp_pos = 0.0
            p_t[0], p_t[1] = pos[0], pos[1]
        kv = params["PSC_VELXY_P"]
        ki = params["PSC_VELXY_I"]
        pos_err_n, pos_err_e = p_t[0] - pos[0], p_t[1] - pos[1]
        err_n = v_t[0] + kp_pos * pos_err_n - vel[0]
        err_e = v_t[1] + kp_pos * pos_err_e - vel[1]
        # AC_PID_2D::update_i: the integrator may not grow along the last limit vector; |I| ≤ IMAX
        i_len = math.hypot(vel_i[0], vel_i[1])
        di_n, di_e = ki * err_n * dt_s, ki * err_e * dt_s
        vel_i[0] += di_n
        vel_i[1] += di_e
        ln, le = self._limit_h
        if di_n * ln + di_e * le > 0.0:
            vel_i[0], vel_i[1] = _limit_2d(vel_i[0], vel_i[1], i_len)
        vel_i[0], vel_i[1] = _limit_2d(vel_i[0], vel_i[1], params["PSC_VELXY_IMAX"] / 100.0)
        a_cmd_n = a_t[0] + kv * err_n + vel_i[0]
        a_cmd_e = a_t[1] + kv * err_e + vel_i[1]
        vz_cmd = v_t[2] + params["PSC_POSZ_P"] * (p_t[2] - pos[2])
        a_cmd_d = a_t[2] + params["PSC_VELZ_P"] * (vz_cmd - vel[2])
        a_max_h = GRAVITY_M_S2 * math.tan(math.radians(max(min(params["ANGLE_MAX"], 8000.0), 1000.0) / 100.0))
        limited = a_cmd_n * a_cmd_n + a_cmd_e * a_cmd_e > a_max_h * a_max_h
        self._limit_h = (a_cmd_n, a_cmd_e) if limited else (0.0, 0.0)
        self._pos_err_h = (pos_err_n, pos_err_e)
        self._vel_err_h = (err_n, err_e)
        a_cmd_n, a_cmd_e = _limit_2d(a_cmd_n, a_cmd_e, a_max_h)
        a_cmd_d = max(-GRAVITY_M_S2, min(GRAVITY_M_S2 * 0.8, a_cmd_d))
        self._fly(dt_s, a_cmd_n, a_cmd_e, a_cmd_d)
