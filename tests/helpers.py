"""Small helpers shared by the integration tests (free ports, process checks, short missions)."""

from __future__ import annotations

import os
import random
import socket
import subprocess
from collections.abc import Sequence
from pathlib import Path


def port_free(port: int, kind: int = socket.SOCK_STREAM) -> bool:
    """Whether ``port`` on 127.0.0.1 can be bound now (``kind``: ``socket.SOCK_STREAM`` or ``SOCK_DGRAM``)."""
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port on 127.0.0.1 the OS has just handed out as free (TCP, or UDP with ``socket.SOCK_DGRAM``)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_udp_port() -> int:
    """A free UDP port on 127.0.0.1."""
    return free_port(socket.SOCK_DGRAM)


def free_base_port(vehicles: int, *, low: int = 20000, high: int = 40000) -> int:
    """A TCP base port such that base + 10·i is free for every vehicle i (checked by binding)."""
    rng = random.Random(os.getpid())
    for _ in range(200):
        base = rng.randrange(low, high - 10 * vehicles)
        if all(port_free(base + 10 * i) for i in range(vehicles)):
            return base
    raise RuntimeError("no free port range found")


def processes_mentioning(text: str) -> list[str]:
    """Command lines of live processes containing ``text`` (this test process excluded)."""
    out = subprocess.run(["ps", "-eo", "pid=,args="], capture_output=True, text=True, check=True).stdout
    me = str(os.getpid())
    return [
        line.strip()
        for line in out.splitlines()
        if text in line and not line.strip().startswith(me + " ") and "ps -eo" not in line
    ]


Keyframe = tuple[float, float, float]
"""A short mission's keyframe: (time_s, vel_n_m_s, vel_e_m_s)."""


def write_velocity_mission(path: Path, keyframes: Sequence[Keyframe], comment: str = "") -> Path:
    """A pilot track through ``keyframes`` (level, heading north), written by the production writer
    (:func:`swarm_follow.missions.write_pilot_track`). Returns ``path``."""
    from swarm_follow import missions

    return missions.write_pilot_track(
        path,
        [t_s for t_s, _, _ in keyframes],
        [(north, east, 0.0) for _, north, east in keyframes],
        [0.0] * len(keyframes),
        [comment] if comment else [],
    )
