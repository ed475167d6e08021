"""Follower control laws: the thesis' v0–v3 (for reproduction) and the project's default ``ffpid``.

Everything is in the local NED frame, per control tick, with the time passed in (``now_s``, seconds on
the follower's clock). The input is the follower's **slot** (:class:`SlotTarget`, built by
:func:`slot_target` from the master estimate and the body-frame formation offset) and its own state
(:class:`OwnState`); the output a :class:`Command`: a velocity (SET_POSITION_TARGET velocity + yaw) or a
position target. Every law commands ``yaw = target.yaw_rad`` (the formation frame's heading): ArduPilot
resets the yaw to WP_YAW_BEHAVIOR when no yaw is sent.

Slot geometry (offset ``r = (right, forward)`` in the formation frame, heading ψ, rate ψ̇, acceleration ψ̈;
the frame is the governed master heading of :mod:`swarm_follow.core.formation_frame`):

    east = right·cosψ + forward·sinψ,      north = −right·sinψ + forward·cosψ
    v_slot = v_master + ω × r_world,       a_slot = a_master + ω̇ × r_world + ω × (ω × r_world)   (ω = ψ̇·ẑ_down)

so with ``r_world = (n, e)`` the rotation terms are ``ω × r = ψ̇·(−e, n)``, ``ω̇ × r = ψ̈·(−e, n)`` and
``ω × (ω × r) = −ψ̇²·(n, e)``.

Laws (``e = slot − own``; ``T`` the prediction time):

- ``followme`` (v0): position target = slot.
- ``predict`` (v1): position target = slot + v_slot·T (the master predicted T ahead along its track).
- ``velocity`` (v2): ``v_NE = (slot + v_slot·T − own)_NE / T``; ``v_D = (slot − own)_D / 1 s`` (the thesis
  reaches the master's altitude in one second, no vertical prediction).
- ``pid`` (v3): per axis ``v = kp·e + ki∫e + kd·de/dt``, ``e`` against the slot predicted ``T`` ahead
  (T = 0 by default); the derivative is a difference quotient *of the error*, as in the thesis.
- ``ffpid`` (default): ``v = v_slot + τ_ff·a_slot + kp·e + ki∫e + kd·(v_slot − v_own)`` with gains from
  :mod:`swarm_follow.design`; the derivative uses measured velocities (no difference quotient, so no spike
  on a back-to-back tick), the integral integrates only below ``i_zone_m`` of error and while the command
  is not saturated, and is clamped to ``i_limit_m_s`` (no wind-up).

Robustness: every velocity law's output passes :func:`limit_velocity` (horizontal speed scaled keeping its
direction; vertical clamped to the climb/descent limits on its own so a climb never slows the horizontal
following; then the change from the previous command limited to ``max_accel_m_s2·dt``). A tick closer
than ``min_dt_s`` to the previous one (a late scheduler firing twice) computes no new derivative and no
integral, and the acceleration limit keeps the command where it was. Non-finite inputs raise
:class:`ControlError` (a ValueError) instead of producing a command that would stop the copter.
"""

from __future__ import annotations

# Each module's __all__: the names listed once, there.
from swarm_follow.core.controllers import laws as _laws
from swarm_follow.core.controllers import registry as _registry
from swarm_follow.core.controllers import slot as _slot
from swarm_follow.core.controllers.laws import *  # noqa: F403
from swarm_follow.core.controllers.registry import *  # noqa: F403
from swarm_follow.core.controllers.slot import *  # noqa: F403

__all__ = [*_laws.__all__, *_registry.__all__, *_slot.__all__]
