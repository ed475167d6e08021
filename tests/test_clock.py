"""The nodes' clock and the drift-free Ticker, on the virtual-time loop: a tick's work is simulated by the
ticking task sleeping, so a stall is exact and the times are deterministic."""

from __future__ import annotations

import asyncio
import itertools

import pytest

from swarm_follow.clock import Clock, Ticker
from swarm_follow.vtime import run_virtual


def _ticks(
    period_s: float, n: int, work_s: list[float], speedup: float = 1.0
) -> tuple[list[float], list[float], Ticker]:
    """Tick ``n`` times; after tick i, spend ``work_s[i]`` simulated seconds (0 when the list is short).
    Returns when each tick fired and the grid time it returned (simulated seconds), and the ticker."""
    fired: list[float] = []
    scheduled: list[float] = []
    holder: list[Ticker] = []

    async def main() -> None:
        clock = Clock(speedup=speedup)
        ticker = Ticker(clock, period_s)
        holder.append(ticker)
        for i in range(n):
            scheduled.append(await ticker.wait())
            fired.append(clock.now_s())
            if i < len(work_s) and work_s[i] > 0:
                await clock.sleep(work_s[i])

    run_virtual(main())
    return fired, scheduled, holder[0]


def test_ticks_sit_on_an_absolute_grid_whatever_each_tick_costs() -> None:
    fired, scheduled, ticker = _ticks(0.1, 50, [0.03, 0.07, 0.01, 0.09] * 13)
    for i, (t, s) in enumerate(zip(fired, scheduled, strict=True)):
        assert t == pytest.approx(
            fired[0] + 0.1 * i, abs=1e-9
        )  # no drift: work inside a period costs nothing
        assert s == pytest.approx(t, abs=1e-9)
    assert ticker.ticks == 50 and ticker.skipped == 0 and ticker.lateness_s == pytest.approx(0.0, abs=1e-9)


def test_a_late_tick_fires_at_once_on_the_last_grid_point_passed_and_the_missed_ones_are_dropped() -> None:
    # tick 3 (at 0.3 s) runs 0.35 s: at 0.65 s the grid points 0.4 and 0.5 are dropped, the tick fires at
    # once for 0.6 (0.05 s late), and the next is back on the grid at 0.7
    fired, scheduled, ticker = _ticks(0.1, 6, [0.0, 0.0, 0.0, 0.35])
    assert scheduled[3:] == pytest.approx([0.3, 0.6, 0.7], abs=1e-9)
    assert fired[4] == pytest.approx(0.65, abs=1e-9) and fired[5] == pytest.approx(0.7, abs=1e-9)
    assert ticker.skipped == 2


def test_two_ticks_are_never_closer_than_half_a_period() -> None:
    # tick 2 runs 0.18 s and fires tick 3 late, at 0.38 s; tick 3 runs 0.03 s: the grid point 0.4 would
    # fire at 0.41 s, 0.03 s after the last tick (the back-to-back pair a derivative turns into a spike),
    # so it is dropped and the next tick is 0.5
    fired, scheduled, ticker = _ticks(0.1, 5, [0.0, 0.0, 0.18, 0.03])
    assert fired == pytest.approx([0.0, 0.1, 0.2, 0.38, 0.5], abs=1e-9)
    assert scheduled == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.5], abs=1e-9)
    assert ticker.skipped == 1
    assert min(b - a for a, b in itertools.pairwise(fired)) >= 0.05 - 1e-9
    # without the rule the pair would have been 0.03 s apart; the last tick's lateness is kept
    assert ticker.lateness_s == pytest.approx(0.0, abs=1e-9)


def test_the_clock_scales_loop_time_by_the_speed_up() -> None:
    seen: dict[str, float] = {}

    async def main() -> None:
        clock = Clock(speedup=10.0)
        loop = asyncio.get_running_loop()
        t0_loop, t0 = loop.time(), clock.now_s()
        await clock.sleep(5.0)  # 5 simulated seconds = 0.5 s of loop time
        seen["loop_s"] = loop.time() - t0_loop
        seen["sim_s"] = clock.now_s() - t0
        seen["to_loop_s"] = clock.to_loop_s(3.0)

    run_virtual(main())
    assert seen["loop_s"] == pytest.approx(0.5, abs=1e-9)
    assert seen["sim_s"] == pytest.approx(5.0, abs=1e-9)
    assert seen["to_loop_s"] == pytest.approx(0.3)
    fired, _, _ = _ticks(1.0, 4, [], speedup=10.0)  # a 1 s period in simulated time at speed-up 10
    assert [round(b - a, 9) for a, b in itertools.pairwise(fired)] == [1.0, 1.0, 1.0]


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_a_period_or_speed_up_that_is_not_positive_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="must be > 0"):
        Clock(speedup=bad)
    with pytest.raises(ValueError, match="must be > 0"):
        Ticker(Clock(), bad)
