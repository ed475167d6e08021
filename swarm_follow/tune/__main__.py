"""``python -m swarm_follow.tune``: the executors' throughput figures (docs/bench/tune.md)."""

from swarm_follow.tune.throughput import measure_executors

measure_executors()
