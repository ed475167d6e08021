"""The formation frame: the heading (and its rate and acceleration) about which the slots are laid out.

Every follower computes it with the same pure code from the same master packets, so all followers agree on
it without talking: :meth:`FormationFrame.update` takes each accepted master packet in the master's own
time (``time_boot_ms``), and :meth:`FormationFrame.at` extrapolates the state to any later master time. The
state at a packet depends only on the packets before it, integrated in fixed steps of master time.

Which heading the frame follows (``mode``):

* ``master``: the master's yaw (ArduSim's FollowMe, ArduPilot FOLLOW with FOLL_OFS_TYPE 1);
* ``track``: the master's course over ground, holding the last course while it flies slower than
  ``track_min_speed_m_s`` (the first course is the master's yaw until it first moves);
* ``fixed``: north-up (FOLL_OFS_TYPE 0): the offsets never rotate.

The governor. A slot at distance ``R`` from the master moves at ``ψ̇·R`` and accelerates at ``ψ̈·R``
(tangential) and ``ψ̇²·R`` (centripetal) on top of the master's own motion, whatever the follower can fly.
A master that yaws 30° in a second swings a 50 m slot 26 m at ~40 m/s. So the frame does not copy the
heading: it tracks it through a rate and acceleration limit derived from the outermost slot's distance and
the followers' caps (:func:`derived_turn_limits`), so every slot stays flyable and the formation turns as
one rigid shape. The limiter is the time-optimal square-root law ArduPilot uses for its own attitude and
position targets (:func:`swarm_follow.core.shaping.sqrt_controller`): the rate asked for is
``sign(e)·√(2·A·(|e| − A/(2k²)))`` beyond ``A/k²`` of error and ``k·e`` inside it, capped at the rate limit,
and reached at no more than the acceleration limit ``A``. A first-order prefilter (``smoothing_s``) in
front of it keeps heading motion too quick to fly from reaching the slots. The heading it is given is the
one the master's autopilot holds (:func:`swarm_follow.core.geo.thrust_vector_heading_rad`), not its Euler
yaw, which at every corner flown at a constant commanded yaw swings ±1–2° with the tilt alone (ArduCopter
SITL: 2.5° peak to peak at up to 0.06 rad/s, 4 m of slot motion at 100 m, where the held heading moves
0.5°).

``limits=None`` disables the governor (``--formation-turn-rate inf``): the frame is the target heading of
the newest packet, with the packet's heading rate in ``master`` mode, as the thesis and ArduSim fly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarm_follow.core.geo import angle_diff_rad, track_rad, wrap_pi
from swarm_follow.core.shaping import saturating_error, sqrt_controller

FRAME_HEADINGS: tuple[str, ...] = ("master", "track", "fixed")
"""The headings a formation frame can follow (``--formation-heading``)."""

SPEED_SHARE = 0.7
"""Share of the followers' horizontal speed cap the outermost slot may use (the master's own speed comes
off it first; the rest is left to the feedback). Below 1 because the cap is a command limit, not what the
airframe sustains: ArduCopter's default frame tops out near 10 m/s at ANGLE_MAX 30° against its drag, and a
turning slot also needs centripetal acceleration."""
ACCEL_SHARE = 0.5
"""Share of the followers' acceleration cap the outermost slot's rotation may use. Half: ArduCopter's GUIDED
shaper gives the copter WPNAV_ACCEL (2.5 m/s² by default), half the 5 m/s² command cap."""
DEFAULT_MAX_RATE_RAD_S = math.radians(12.0)
"""The derived rate limit never exceeds this (12 °/s, a brisk pilot's yaw). A tight formation (a 15 m
circle) would otherwise be allowed 30 °/s or more by the speed budget: its slots then sweep round at 8 m/s,
faster than the separation layer's stopping distance allows between neighbours 15 m apart."""
MIN_ACCEL_SHARE = 0.1
"""The angular acceleration limit never falls below this share of the accel budget (the frame always turns,
slowly, whatever the master does)."""
MIN_RATE_SHARE = 0.05
"""Beyond the speed budget the rate limit is this share of what the followers' speed cap leaves above the
master's speed (the outermost slot's distance turning it into a rate). A master flying at the speed budget
leaves nothing for the rotation: the formation then turns (almost) only where the master slows, as it does
at an AUTO corner, rather than asking its outer slots for more speed than they have; a master at the cap
(ArduCopter's AUTO legs at WPNAV_SPEED fly at what the followers' airframe sustains) stops it altogether,
where a fixed floor went on adding its few tenths of m/s to one side of the formation for the whole leg."""


LAP_MARGIN_RAD = 0.2
"""Beyond the lead at which the governor turns at its rate limit, how much lead a dropped lap leaves the frame
(:meth:`FormationFrame._laps_to_drop`): the prefiltered target lags the raw one by its smoothing."""


MAX_EXTRAPOLATION_S = 10.0
"""How far past its newest packet :meth:`FormationFrame.at` extrapolates the frame; beyond it the frame holds
that state. Followers stop following within ``--master-timeout`` (at most 5 s), so their flights never reach
it; it bounds the cost of a ground station asking for the frame of a master long silent (the integration
runs in fixed steps: an hour's extrapolation was 180,000 of them per screen refresh)."""


class FrameError(ValueError):
    """A formation frame that cannot be built (one clear line)."""


def check_frame_options(formation_heading: str, turn_rate_deg_s: float | None) -> None:
    """Raise :class:`FrameError` (one line) for a ``--formation-heading`` or ``--formation-turn-rate`` that
    cannot be flown."""
    if formation_heading not in FRAME_HEADINGS:
        raise FrameError(
            f"formation heading must be one of {', '.join(FRAME_HEADINGS)}, got {formation_heading!r}"
        )
    if turn_rate_deg_s is not None and not turn_rate_deg_s > 0:
        raise FrameError(f"formation turn rate must be > 0 deg/s (or inf), got {turn_rate_deg_s!r}")


@dataclass(frozen=True)
class TurnLimits:
    """How fast the formation frame may turn; ``speed_budget_m_s`` is the slot speed the rotation may use at
    hover (the rate limit falls as the master flies faster: :meth:`max_rate_rad_s`)."""

    outer_radius_m: float
    """Horizontal distance of the outermost slot from the master."""
    speed_budget_m_s: float
    accel_budget_m_s2: float
    max_rate_cap_rad_s: float = math.inf
    """An explicit rate limit (``--formation-turn-rate``) on top of the derived one."""

    def max_rate_rad_s(self, master_speed_m_s: float) -> float:
        """Rate limit at this master ground speed: what the speed budget leaves for the rotation, and beyond
        the budget :data:`MIN_RATE_SHARE` of what the speed cap leaves."""
        left = (self.speed_budget_m_s - master_speed_m_s) / self.outer_radius_m
        cap_left = max(self.speed_budget_m_s / SPEED_SHARE - master_speed_m_s, 0.0) / self.outer_radius_m
        return min(self.max_rate_cap_rad_s, max(MIN_RATE_SHARE * cap_left, left))

    def max_accel_rad_s2(self, rate_rad_s: float, master_accel_m_s2: float = 0.0) -> float:
        """Angular acceleration limit: the tangential share of the accel budget that the master's own
        horizontal acceleration and the rotation's centripetal term leave.

        The outermost slot accelerates with the master *and* with the rotation, and the follower flying it
        has one acceleration to give to both: a master braking out of a reversal at the airframe's limit
        leaves the frame (almost) nothing to turn with, so the frame waits (at
        :data:`MIN_ACCEL_SHARE` of the budget) instead of asking the outer followers for twice what they can
        fly. (Without this, in the 30-minute soak — 5 followers on a 15 m circle, a master reversing at
        7 m/s while yawing — a follower fell 14 m behind its slot and the master flew to within 2.1 m of
        it; with it, the closest approach was 10.1 m, as with no governor at all.)"""
        budget = max(
            self.accel_budget_m_s2 - max(master_accel_m_s2, 0.0), MIN_ACCEL_SHARE * self.accel_budget_m_s2
        )
        centripetal = rate_rad_s * rate_rad_s * self.outer_radius_m
        tangential = math.sqrt(max(budget**2 - centripetal**2, 0.0))
        return max(tangential, MIN_ACCEL_SHARE * self.accel_budget_m_s2) / self.outer_radius_m


def derived_turn_limits(
    outer_radius_m: float,
    max_speed_h_m_s: float,
    max_accel_m_s2: float,
    *,
    max_rate_rad_s: float | None = None,
) -> TurnLimits | None:
    """Turn limits at which every slot out to ``outer_radius_m`` stays flyable for followers capped at
    ``max_speed_h_m_s`` and ``max_accel_m_s2`` (:data:`SPEED_SHARE`, :data:`ACCEL_SHARE`).

    ``max_rate_rad_s``: an explicit cap on top (None: :data:`DEFAULT_MAX_RATE_RAD_S`; ``inf`` disables the
    governor: returns None). A formation whose slots all sit on the master (radius 0) needs no governor either.
    """
    if max_rate_rad_s is not None and not max_rate_rad_s > 0:
        raise FrameError(f"formation turn rate must be > 0 (or inf), got {max_rate_rad_s}")
    if max_rate_rad_s == math.inf or not outer_radius_m > 0:
        return None
    for name, value in (("speed cap", max_speed_h_m_s), ("acceleration cap", max_accel_m_s2)):
        if not value > 0:
            raise FrameError(f"formation frame: follower {name} must be > 0, got {value}")
    speed = min(max_speed_h_m_s, 30.0)  # an uncapped follower (inf) still gets a finite, flyable turn
    accel = min(max_accel_m_s2, 10.0)
    return TurnLimits(
        outer_radius_m=float(outer_radius_m),
        speed_budget_m_s=SPEED_SHARE * speed,
        accel_budget_m_s2=ACCEL_SHARE * accel,
        max_rate_cap_rad_s=DEFAULT_MAX_RATE_RAD_S if max_rate_rad_s is None else float(max_rate_rad_s),
    )


def frame_for(
    formation_heading: str,
    outer_radius_m: float,
    max_speed_h_m_s: float,
    max_accel_m_s2: float,
    turn_rate_deg_s: float | None,
) -> FormationFrame:
    """The formation frame a swarm flies: ``--formation-heading``, the outermost slot's distance, the
    followers' caps and ``--formation-turn-rate`` (None: derived; inf: ungoverned). Every follower and the
    ground station build theirs with this, so they all keep the same one."""
    limits = derived_turn_limits(
        outer_radius_m,
        max_speed_h_m_s,
        max_accel_m_s2,
        max_rate_rad_s=None if turn_rate_deg_s is None else math.radians(turn_rate_deg_s),
    )
    return FormationFrame(formation_heading, limits)


@dataclass(frozen=True)
class FrameState:
    """The frame at master time ``time_s``: heading (wrapped to [-π, π)), rate and angular acceleration."""

    time_s: float
    heading_rad: float
    rate_rad_s: float
    accel_rad_s2: float


class FormationFrame:
    """The frame one follower keeps (module docstring). Pure: no clock, no I/O."""

    def __init__(
        self,
        mode: str = "master",
        limits: TurnLimits | None = None,
        *,
        track_min_speed_m_s: float = 1.0,
        smoothing_s: float = 0.5,
        gain_1_s: float = 1.0,
        step_s: float = 0.02,
    ) -> None:
        if mode not in FRAME_HEADINGS:
            raise FrameError(
                f"unknown formation heading {mode!r}; choose one of: {', '.join(FRAME_HEADINGS)}"
            )
        for name, value in (("track_min_speed_m_s", track_min_speed_m_s), ("step_s", step_s)):
            if not (math.isfinite(value) and value > 0):
                raise FrameError(f"formation frame: {name} must be > 0, got {value}")
        if not (math.isfinite(smoothing_s) and smoothing_s >= 0):
            raise FrameError(f"formation frame: smoothing_s must be >= 0, got {smoothing_s}")
        self.mode = mode
        self.limits = limits
        self.track_min_speed_m_s = float(track_min_speed_m_s)
        self.smoothing_s = float(smoothing_s)
        self.gain_1_s = float(gain_1_s)
        self.step_s = float(step_s)
        self._state: FrameState | None = None
        self._lead_rad = 0.0
        """How far the prefiltered target is ahead of the frame (unwrapped)."""
        self._target_lead_rad = 0.0
        """How far the newest target is ahead of the frame (unwrapped: less than a lap beyond the margin of
        :meth:`_laps_to_drop`)."""
        self._target_rad = 0.0
        self._master_speed_m_s = 0.0
        self._master_accel_m_s2 = 0.0
        self._course_rad: float | None = None

    @property
    def governed(self) -> bool:
        return self.limits is not None and self.mode != "fixed"

    @property
    def started(self) -> bool:
        return self._state is not None

    def target_heading_rad(self, heading_rad: float, vel_n_m_s: float, vel_e_m_s: float) -> float:
        """The heading this frame's mode follows, for one master sample (updates the held course)."""
        if self.mode == "fixed":
            return 0.0
        if self.mode == "master":
            return wrap_pi(heading_rad)
        if math.hypot(vel_n_m_s, vel_e_m_s) >= self.track_min_speed_m_s:
            self._course_rad = wrap_pi(track_rad(vel_n_m_s, vel_e_m_s))
        elif self._course_rad is None:
            return wrap_pi(heading_rad)
        return self._course_rad

    def update(
        self,
        master_time_s: float,
        heading_rad: float,
        heading_rate_rad_s: float,
        vel_n_m_s: float,
        vel_e_m_s: float,
        acc_n_m_s2: float = 0.0,
        acc_e_m_s2: float = 0.0,
    ) -> None:
        """Take one accepted master packet (its own time, yaw, yaw rate, ground velocity and horizontal
        acceleration: zeros when the packet carries none).

        Packets not newer than the last are ignored (the packet filter drops them before this anyway)."""
        values = (
            master_time_s,
            heading_rad,
            heading_rate_rad_s,
            vel_n_m_s,
            vel_e_m_s,
            acc_n_m_s2,
            acc_e_m_s2,
        )
        if not all(math.isfinite(v) for v in values):
            return
        if self._state is not None and master_time_s <= self._state.time_s:
            return
        target = self.target_heading_rad(heading_rad, vel_n_m_s, vel_e_m_s)
        self._master_speed_m_s = math.hypot(vel_n_m_s, vel_e_m_s)
        self._master_accel_m_s2 = math.hypot(acc_n_m_s2, acc_e_m_s2)
        if self._state is None or not self.governed:
            rate = heading_rate_rad_s if self.limits is None and self.mode == "master" else 0.0
            self._state = FrameState(master_time_s, target, rate, 0.0)
            self._target_rad = target
            return
        self._state, self._lead_rad, self._target_lead_rad = self._integrate(master_time_s)
        # The target's lead over the frame, unwrapped: a master spinning faster than the formation may turn
        # is followed round in its direction (up to a lap behind, plus the margin of _laps_to_drop), never
        # reversed on at ±180°.
        self._target_lead_rad += angle_diff_rad(target, self._target_rad)
        self._target_rad = target
        laps = self._laps_to_drop()
        self._target_lead_rad -= laps * 2.0 * math.pi
        self._lead_rad -= laps * 2.0 * math.pi

    def _laps_to_drop(self) -> int:
        """Whole laps both leads (the raw and the prefiltered target's) are ahead of the frame beyond a
        margin: the lead at which the governor already asks for its rate limit, plus
        :data:`LAP_MARGIN_RAD`, at most π. A frame that a faster-spinning master laps keeps turning at its
        limit through the drop: dropping down to a lead of almost 0 made it brake for a moment as the
        master's heading came round past it, once per lap (a 1.5 m/s bump at a 100 m slot)."""
        lead, target_lead = self._lead_rad, self._target_lead_rad
        if lead * target_lead <= 0.0:
            return 0
        assert self._state is not None and self.limits is not None
        rate = self._state.rate_rad_s
        max_rate = self.limits.max_rate_rad_s(self._master_speed_m_s)
        max_accel = self.limits.max_accel_rad_s2(rate, self._master_accel_m_s2)
        margin = min(math.pi, saturating_error(max_rate, self.gain_1_s, max_accel) + LAP_MARGIN_RAD)
        ahead = min(abs(lead), abs(target_lead)) - margin
        if ahead < 2.0 * math.pi:
            return 0
        return int(math.copysign(math.trunc(ahead / (2.0 * math.pi)), lead))

    def at(self, master_time_s: float) -> FrameState:
        """The frame at master time ``master_time_s`` (≥ the last packet's; earlier gives the last state, and
        more than :data:`MAX_EXTRAPOLATION_S` later the state at that horizon)."""
        if self._state is None:
            raise FrameError("formation frame: no master packet yet")
        state = self._state
        master_time_s = min(master_time_s, state.time_s + MAX_EXTRAPOLATION_S)
        if not master_time_s > state.time_s:
            return state
        if not self.governed:
            dt = master_time_s - state.time_s
            return FrameState(master_time_s, wrap_pi(state.heading_rad + state.rate_rad_s * dt),
                              state.rate_rad_s, 0.0)  # fmt: skip
        return self._integrate(master_time_s)[0]

    def _integrate(self, until_s: float) -> tuple[FrameState, float, float]:
        """Step the prefilter and the limiter from the last state to ``until_s`` (fixed steps, then a
        remainder). Returns the state and the prefiltered and raw targets' leads over the frame there; only
        :meth:`update` stores them, so extrapolating on a control tick never changes what the next packet
        starts from."""
        assert self._state is not None and self.limits is not None
        limits = self.limits
        t = self._state.time_s
        psi = self._state.heading_rad
        rate = self._state.rate_rad_s
        accel = self._state.accel_rad_s2
        lead, target_lead = self._lead_rad, self._target_lead_rad
        step_s, smoothing_s = self.step_s, self.smoothing_s
        # the same at every step of this stretch: the master's speed, and the prefilter's gain for a full step
        max_rate = limits.max_rate_rad_s(self._master_speed_m_s)
        full_step_gain = 1.0 - math.exp(-step_s / smoothing_s) if smoothing_s > 0 else 1.0
        while t < until_s - 1e-12:
            h = min(step_s, until_s - t)
            if smoothing_s > 0:
                gain = full_step_gain if h == step_s else 1.0 - math.exp(-h / smoothing_s)
                lead += (target_lead - lead) * gain
            else:
                lead = target_lead
            max_accel = limits.max_accel_rad_s2(rate, self._master_accel_m_s2)
            wanted = sqrt_controller(lead, self.gain_1_s, max_accel, h)
            wanted = min(max(wanted, -max_rate), max_rate)
            # the acceleration that reaches the wanted rate in a full step, for the step or the part of it
            # left: over a sliver of a step (a tick a hair past a step's end) (wanted - rate) / h would
            # turn a rounding-sized difference into the full acceleration limit, and that into the slots'
            # feed-forward
            accel = min(max((wanted - rate) / step_s, -max_accel), max_accel)
            new_rate = rate + accel * h
            turned = 0.5 * (rate + new_rate) * h
            psi += turned
            lead -= turned
            target_lead -= turned
            rate = new_rate
            t += h
        return FrameState(until_s, wrap_pi(psi), rate, accel), lead, target_lead


__all__ = [
    "FRAME_HEADINGS",
    "MAX_EXTRAPOLATION_S",
    "FormationFrame",
    "FrameError",
    "FrameState",
    "TurnLimits",
    "check_frame_options",
    "derived_turn_limits",
    "frame_for",
]
