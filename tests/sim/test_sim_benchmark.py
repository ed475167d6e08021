"""``python -m swarm_follow.sim.benchmark``: the simulator's own capacity benchmark runs and measures."""

from __future__ import annotations

import re

import pytest

from swarm_follow.sim import benchmark


def test_the_simulator_benchmark_measures_its_vehicles_in_virtual_and_in_real_time(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Two vehicles: the in-process CPU cost per simulated second, then a short real-time run over TCP
    whose clients saw the vehicles' clocks advance and their positions arrive."""
    assert benchmark.main(["--vehicles", "2", "--seconds", "2", "--warmup", "1"]) == 0
    out = capsys.readouterr().out
    cost = re.search(r"^\s+2\s+([0-9.]+) = \d+ % of one core at speedup 1$", out, re.MULTILINE)
    assert cost is not None, out
    assert float(cost.group(1)) > 0.0
    assert "real time over TCP (load average now: " in out
    row = re.search(
        r"^\s+2\s+([0-9.]+)\s+([0-9.]+)\s+([0-9.]+)\s+([0-9.]+)\s+([0-9.]+)/([0-9.]+)$", out, re.MULTILINE
    )
    assert row is not None, out
    realtime_factor, position_rate_hz, sim_cpu_pct = (float(row.group(i)) for i in (1, 2, 3))
    assert realtime_factor > 0.0  # the slowest vehicle's simulated clock advanced over the window
    assert position_rate_hz > 0.0  # every client received GLOBAL_POSITION_INT in the window
    assert sim_cpu_pct > 0.0


def test_the_simulator_benchmark_refuses_a_bad_vehicle_count_in_one_line(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as exit_info:
        benchmark.main(["--vehicles", "many"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        err[-1]
        == "python -m swarm_follow.sim.benchmark: error: argument --vehicles: invalid int value: 'many'"
    )
