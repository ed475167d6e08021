"""``python -m swarm_follow.sim --vehicles 3``: the embedded simulator (see :mod:`swarm_follow.sim.command`)."""

from __future__ import annotations

import argparse
import sys

from swarm_follow.sim.command import SimOptions, run_sim


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m swarm_follow.sim", description="ArduCopter-like simulator"
    )
    parser.add_argument("--vehicles", type=int, default=1, help="number of vehicles (sysid 1..N)")
    parser.add_argument("--home", default="39.4825,-0.3465,10,0", help="LAT,LON[,ALT[,HDG]] of vehicle 1")
    parser.add_argument("--layout", default="line", choices=["line", "grid"], help="ground layout")
    parser.add_argument("--spacing", type=float, default=5.0, help="ground spacing between vehicles (m)")
    parser.add_argument("--speedup", type=float, default=1.0, help="simulated time per real second")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", action="append", default=[], help="extra link udpout:HOST:PORT (repeatable)")
    parser.add_argument(
        "--ready-delay", type=float, default=3.0, help="seconds until EKF/GPS ready (SITL: ~40)"
    )
    parser.add_argument("--host", default="127.0.0.1", help="TCP listen address")
    parser.add_argument("--base-port", type=int, default=5760, help="TCP port of vehicle 1 (+10 per vehicle)")
    parser.add_argument("--wind", default="", help="SPEED,FROM_DEG (m/s, deg)")
    parser.add_argument("--gps-noise", type=float, default=0.0, help="GPS position noise std (m)")
    args = parser.parse_args(argv)
    return run_sim(
        SimOptions(
            vehicles=args.vehicles,
            home=args.home,
            layout=args.layout,
            spacing_m=args.spacing,
            speedup=args.speedup,
            base_port=args.base_port,
            seed=args.seed,
            out=args.out,
            ready_delay_s=args.ready_delay,
            host=args.host,
            wind=args.wind,
            gps_noise_m=args.gps_noise,
        )
    )


if __name__ == "__main__":
    sys.exit(main())
