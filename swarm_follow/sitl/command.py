"""``swarm-follow sitl``: start N ArduCopter SITL instances and supervise them until Ctrl-C.

:func:`run_sitl` mirrors :func:`swarm_follow.sim.command.run_sim` (same flags, the
:class:`~swarm_follow.sim.command.VehicleOptions` that start its :class:`SitlOptions`; same output): it validates
its inputs (one ``error:`` line and exit code 2 on bad input or when no SITL binary is found), starts the
instances, prints ``vehicle i (sysid s): tcp:127.0.0.1:PORT`` per vehicle once each listens (flushed, so a
supervising process such as ``swarm-follow run --backend ardupilot`` can read them), and stays alive as
their supervisor (SITL exits when its parent dies) until SIGINT/SIGTERM, then stops every instance by PID.
Exit codes: 0 clean stop, 1 an instance failed to start or died, 2 bad input / no binary.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from swarm_follow.sim.command import SimArgumentError, VehicleOptions, parse_home
from swarm_follow.sitl.launcher import (
    SitlConfigError,
    SitlError,
    SitlNotFound,
    SitlSwarm,
    SitlSwarmConfig,
    load_locations,
)


@dataclass
class SitlOptions(VehicleOptions):
    """``swarm-follow sitl``'s options: the flags shared with ``swarm-follow sim``, then the folder of the
    instances' working directories (None: ``./sitl``), the ``arducopter`` binary (None: looked up) and extra
    parameter defaults files. ``home`` may also be a name from ``sitl/locations.txt`` (e.g. ``UPV``)."""

    workdir: Path | str | None = None
    sitl_binary: Path | str | None = None
    defaults: list[Path] | None = None


def run_sitl(options: SitlOptions, *, stdout: TextIO | None = None, stderr: TextIO | None = None) -> int:
    """Run SITL instances until SIGINT/SIGTERM (see the module docstring)."""
    so = stdout if stdout is not None else sys.stdout
    se = stderr if stderr is not None else sys.stderr
    o = options
    try:
        home_tuple = parse_home(load_locations().get(o.home.strip().upper(), o.home))
        config = SitlSwarmConfig(
            n_vehicles=o.vehicles,
            workdir=Path(o.workdir) if o.workdir is not None else Path("sitl"),
            home=home_tuple,
            layout=o.layout,
            spacing_m=o.spacing_m,
            base_port=o.base_port,
            speedup=o.speedup,
            binary=Path(o.sitl_binary) if o.sitl_binary is not None else None,
            defaults=o.defaults,
        )
        swarm = SitlSwarm(config)
    except SitlNotFound as exc:
        print(f"error: {exc}", file=se)
        return 2
    except (SimArgumentError, SitlConfigError) as exc:
        print(f"error: {exc}", file=se)
        return 2
    wall_start_s = time.monotonic()
    try:
        code = asyncio.run(_supervise(swarm, so, se))
    except KeyboardInterrupt:
        code = 0
    finally:
        swarm.stop_now()
    print(f"SITL stopped after {time.monotonic() - wall_start_s:.1f} s wall", file=so)
    so.flush()
    return code


async def _supervise(swarm: SitlSwarm, so: TextIO, se: TextIO) -> int:
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    try:
        try:
            swarm.start()
            await swarm.wait_listening()
        except SitlError as exc:
            print(f"error: {exc}", file=se)
            return 1
        print(
            f"SITL {swarm.binary} (defaults: {', '.join(str(p) for p in swarm.defaults) or 'none'})", file=so
        )
        for inst in swarm.instances:
            print(f"vehicle {inst.index + 1} (sysid {inst.sysid}): {inst.connection}", file=so)
        print(f"working directories under {swarm.workdir}; Ctrl-C stops every instance", file=so)
        so.flush()
        while not stop.is_set():
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), timeout=0.5)
            dead = [i for i in swarm.instances if not i.alive()]
            if dead and not stop.is_set():
                inst = dead[0]
                code = inst.process.returncode if inst.process is not None else None
                print(
                    f"error: SITL vehicle {inst.index + 1} exited with code {code}; see {inst.log_path}",
                    file=se,
                )
                return 1
        return 0
    finally:
        await swarm.stop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.remove_signal_handler(sig)


__all__ = ["SitlOptions", "run_sitl"]
