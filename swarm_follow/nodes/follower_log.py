"""The follower's log row: one per control tick, its own fix beside its belief of the master, the slot it
aims at, the command sent and the safety layer's interventions (the columns of
:data:`swarm_follow.runlog.FOLLOWER_COLUMNS`)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from swarm_follow.core import controllers, estimation, safety
from swarm_follow.nodes.common import OwnFix, ned_columns, separation_m

if TYPE_CHECKING:
    from swarm_follow.nodes.follower import FollowerNode


def nearest_distance_m(pos_ned_m: np.ndarray, others_ned_m: list[np.ndarray]) -> float:
    """The distance from ``pos_ned_m`` to the nearest of ``others_ned_m`` (NaN without any), on floats: a
    node's row has one to a few dozen of them, where numpy's per-call cost is most of the work."""
    if not others_ned_m:
        return math.nan
    return min(separation_m(pos_ned_m, other) for other in others_ned_m)


def write_log_row(
    node: FollowerNode,
    tick_s: float,
    now_s: float,
    fix: OwnFix,
    estimate: estimation.MasterEstimate | None,
    target: controllers.SlotTarget | None,
    command: controllers.Command | None,
    interventions: list[safety.Intervention],
) -> None:
    """Write ``node``'s row for this tick to its log sink (nothing when it has none)."""
    sink = node.io.log
    if sink is None:
        return
    nan3 = (math.nan, math.nan, math.nan)
    slot = target.pos_ned_m if target is not None else nan3
    slot_vel = target.vel_ned_m_s if target is not None else nan3
    master = estimate.pos_ned_m if estimate is not None else nan3
    master_vel = estimate.vel_ned_m_s if estimate is not None else nan3
    cmd = command.vel_ned_m_s if command is not None and command.kind == "velocity" else nan3
    belief_error_m = separation_m(fix.pos_ned_m, target.pos_ned_m) if target is not None else math.nan
    kinds = sorted({i.kind for i in interventions if i.kind not in ("speed_cap", "accel_cap")})
    # The frame heading at the fix's time (the slot is computed for the tick's time ``now_s``).
    frame_at_fix_rad = (
        target.yaw_rad - target.yaw_rate_rad_s * (now_s - fix.time_s) if target is not None else math.nan
    )
    others = [pos for _, pos, _ in node.peers.values()]
    if estimate is not None:
        others.append(estimate.pos_ned_m)
    nearest_m = nearest_distance_m(fix.pos_ned_m, others)
    sink.row(
        t_s=fix.time_s,
        tick_s=tick_s,
        tick_lateness_s=now_s - tick_s,
        time_boot_ms=fix.time_boot_ms,
        phase=node.phase,
        **fix.columns(),
        yaw_rad=fix.heading_rad,
        slot_index=node.config.slot_index,
        offset_right_m=node.offset_body_m[0],
        offset_forward_m=node.offset_body_m[1],
        offset_down_m=node.config.offset_down_m,
        **ned_columns("master_", master, master_vel),
        master_heading_rad=estimate.heading_rad if estimate is not None else math.nan,
        master_heading_rate_rad_s=estimate.heading_rate_rad_s if estimate is not None else math.nan,
        frame_heading_rad=frame_at_fix_rad,
        frame_heading_rate_rad_s=target.yaw_rate_rad_s if target is not None else math.nan,
        **ned_columns("slot_", slot, slot_vel),
        belief_error_m=belief_error_m,
        cmd_vel_n_m_s=cmd[0],
        cmd_vel_e_m_s=cmd[1],
        cmd_vel_d_m_s=cmd[2],
        cmd_yaw_rad=command.yaw_rad if command is not None else math.nan,
        cmd_limited=1 if interventions else 0,
        safety_state="+".join(kinds) if kinds else node.monitor.state.value,
        master_age_s=estimate.age_s if estimate is not None else math.nan,
        master_seq=node.packet_filter.last_seq(node.master_sysid) if node.master_sysid else math.nan,
        packets_received=node.stats.packets_accepted,
        packets_rejected=node.stats.packets_rejected,
        packets_lost=node.stats.master_packets_lost,
        packets_implausible=node.stats.packets_implausible,
        sysid_collisions=len(node.stats.sysid_collisions),
        commands_sent=node.stats.commands_sent,
        nearest_vehicle_m=nearest_m,
    )
