"""``python -m swarm_follow.bench [options]``: the same command line as ``swarm-follow bench``."""

from swarm_follow.bench.cli import main

raise SystemExit(main())
