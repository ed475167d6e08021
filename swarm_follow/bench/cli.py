"""The benchmark's command line, declared once: ``python -m swarm_follow.bench`` and ``swarm-follow bench``
(which hands its arguments here) parse the same options into :func:`swarm_follow.bench.run.run_bench`."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from swarm_follow.bench.matrix import DEFAULT_LATENCIES_S, DEFAULT_LOSSES, DEFAULT_PERIODS_S
from swarm_follow.bench.run import run_bench

CLI_JITTERS_S: tuple[float, ...] = (0.0, 0.05)
"""The command line's jitters: every latency > 0 flies without jitter and with U(0, 50 ms) on top (the
Python default, :data:`swarm_follow.bench.matrix.DEFAULT_JITTERS_S`, only with it)."""
CLI_SCALE_COUNTS: tuple[int, ...] = (1, 5, 10, 20)
"""The command line's follower counts of ``--scale`` (``--scale-counts 1,5,10,20,50`` adds the 50)."""
MAX_WORKERS = 64
MAX_FOLLOWERS = 50


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _names(text: str) -> list[str]:
    return [v.strip() for v in text.split(",") if v.strip()]


def _percentages(text: str) -> list[float]:
    return [v / 100.0 for v in _floats(text)]


def _csv(values: Sequence[float], scale: float = 1.0) -> str:
    return ",".join(f"{scale * v:g}" for v in values)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``swarm-follow bench: error: ...``, exit code 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def parser() -> argparse.ArgumentParser:
    """The options of ``swarm-follow bench`` and ``python -m swarm_follow.bench`` (the only definition)."""
    p = _Parser(
        prog="swarm-follow bench",
        description="Benchmark the follower laws: controllers × estimators × missions × periods × loss × latency.",
    )
    flag = argparse.BooleanOptionalAction
    p.add_argument("--controllers", metavar="NAMES", type=_names, help="Comma-separated laws (default: all).")
    p.add_argument(
        "--estimators", metavar="NAMES", type=_names, help="Comma-separated estimators (default: all)."
    )
    p.add_argument(
        "--missions", metavar="NAMES", type=_names, help="Missions, names or paths (default: shipped)."
    )
    p.add_argument("--periods", metavar="SECONDS", dest="periods_s", type=_floats, default=_csv(DEFAULT_PERIODS_S),
                   help="Broadcast periods, s (default: %(default)s).")  # fmt: skip
    p.add_argument("--loss", metavar="PERCENT", dest="losses", type=_percentages, default=_csv(DEFAULT_LOSSES, 100.0),
                   help="Packet loss, percent (default: %(default)s).")  # fmt: skip
    p.add_argument("--latency", metavar="SECONDS", dest="latencies_s", type=_floats, default=_csv(DEFAULT_LATENCIES_S),
                   help="Broadcast latencies, s (default: %(default)s).")  # fmt: skip
    p.add_argument("--jitter", metavar="SECONDS", dest="jitters_s", type=_floats, default=_csv(CLI_JITTERS_S),
                   help="Broadcast jitters, s (default: %(default)s).")  # fmt: skip
    p.add_argument(
        "--followers", metavar="N", type=int, default=1, help="Followers per flight (default: %(default)s)."
    )
    p.add_argument("--quick", action=flag, default=False, help="A one-minute subset.")
    p.add_argument("--full", action=flag, default=False,
                   help="The whole cross product instead of the pruned matrix.")  # fmt: skip
    p.add_argument("--realtime", action=flag, default=False,
                   help="Real processes and UDP instead of virtual time.")  # fmt: skip
    p.add_argument("--scale", action=flag, default=False,
                   help="Real-time scale runs (1, 5, 10, 20, 50 followers).")  # fmt: skip
    p.add_argument("--scale-counts", metavar="COUNTS", dest="scale_counts", type=lambda s: [int(v) for v in _floats(s)],
                   default=_csv(CLI_SCALE_COUNTS),
                   help="Follower counts of the scale runs (default: %(default)s).")  # fmt: skip
    p.add_argument("--out", metavar="DIR", dest="out_dir", type=Path, default=Path("runs/bench"),
                   help="Output folder (default: %(default)s).")  # fmt: skip
    p.add_argument("--resume", action=flag, default=False,
                   help="Keep the flights already in --out, fly the rest.")  # fmt: skip
    p.add_argument(
        "--workers",
        metavar="N",
        type=int,
        default=2,
        help="Parallel flights (processes) (default: %(default)s).",
    )
    p.add_argument(
        "--seed", metavar="N", type=int, default=0, help="Seed of the network model (default: %(default)s)."
    )
    p.add_argument("--backend", metavar="NAME", default="embedded",
                   help="embedded, or ardupilot (SITL; real time; the --scale runs too) (default: %(default)s).")  # fmt: skip
    p.add_argument("--faults", action=flag, default=False,
                   help="The fault-injection table instead of the matrix.")  # fmt: skip
    p.add_argument("--executor", metavar="NAME", default="local",
                   help="Where virtual-time flights run: local (processes) or ray (default: %(default)s).")  # fmt: skip
    p.add_argument(
        "--address",
        metavar="ADDRESS",
        help="Ray cluster HOST:PORT, ray://HOST:PORT or auto (default: a local Ray).",
    )
    return p


def parse_args(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Parse the options into :func:`run_bench` keyword arguments plus ``faults`` (exit code 2 and one
    line on a bad option, as ``argparse`` exits)."""
    p = parser()
    args = vars(p.parse_args(argv))
    if not args["faults"]:
        if not 1 <= args["workers"] <= MAX_WORKERS:
            p.error(f"--workers must be between 1 and {MAX_WORKERS}, got {args['workers']}")
        if not 1 <= args["followers"] <= MAX_FOLLOWERS:
            p.error(f"--followers must be between 1 and {MAX_FOLLOWERS}, got {args['followers']}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """``swarm-follow bench [options]`` / ``python -m swarm_follow.bench [options]``: the exit code."""
    try:
        kwargs = parse_args(argv)
    except SystemExit as exc:  # --help, or a bad option (its line is printed)
        return exc.code if isinstance(exc.code, int) else 2
    if kwargs.pop("faults"):
        from swarm_follow.bench.faults import run_faults

        return run_faults(kwargs["out_dir"], workers=max(1, kwargs["workers"]))
    return run_bench(**kwargs)
