"""The virtual-time loop (swarm_follow.vtime): time jumps, real descriptors and other threads still reach
it, and the garbage-collection policy of a flight (swarm_follow.gcpolicy) is undone after it."""

from __future__ import annotations

import asyncio
import gc
import os
import signal
import socket
import threading

from swarm_follow.gcpolicy import YOUNG_THRESHOLD, fewer_collections
from swarm_follow.vtime import run_virtual


async def _ticking(period_s: float, until: asyncio.Future[object]) -> int:
    """Tick every ``period_s`` until ``until`` is done (the loop is never idle); the ticks counted."""
    ticks = 0
    while not until.done() and ticks < 10_000_000:
        await asyncio.sleep(period_s)
        ticks += 1
    return ticks


def test_an_hour_of_timers_runs_on_the_virtual_clock() -> None:
    async def flight() -> tuple[float, int]:
        loop = asyncio.get_running_loop()
        done = loop.create_future()
        loop.call_later(3600.0, done.set_result, None)
        ticks = await _ticking(0.02, done)
        return loop.time(), ticks

    virtual_s, ticks = run_virtual(flight())
    assert 3600.0 <= virtual_s < 3600.05
    assert abs(ticks - 180_000) <= 1  # 0.02 s steps add up to 3600 s within one step


def test_a_real_datagram_reaches_a_busy_virtual_loop() -> None:
    """A socket registered beside the loop's own wake-up pipe is polled on every pass."""
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.setblocking(False)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    async def flight() -> tuple[bytes, int]:
        loop = asyncio.get_running_loop()
        got: asyncio.Future[bytes] = loop.create_future()
        loop.add_reader(receiver.fileno(), lambda: got.done() or got.set_result(receiver.recv(100)))
        ticking = asyncio.create_task(_ticking(0.01, got))
        await asyncio.sleep(0.05)
        sender.sendto(b"hello", receiver.getsockname())
        data = await asyncio.wait_for(got, 36_000.0)
        loop.remove_reader(receiver.fileno())
        return data, await ticking

    try:
        data, ticks = run_virtual(flight())
    finally:
        receiver.close()
        sender.close()
    assert data == b"hello"
    assert ticks < 3_600_000  # it arrived while the loop was ticking, before the bound


def test_a_signal_reaches_a_busy_virtual_loop() -> None:
    """With only the loop's wake-up pipe registered, the pipe (which carries signals to the loop) is polled
    one pass in 64: a signal still arrives while timers keep the loop busy."""

    async def flight() -> int:
        loop = asyncio.get_running_loop()
        done = loop.create_future()
        loop.add_signal_handler(signal.SIGUSR1, done.set_result, "signalled")
        try:
            ticking = asyncio.create_task(_ticking(0.01, done))
            threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGUSR1)).start()
            assert await asyncio.wait_for(done, 36_000.0) == "signalled"  # an error, not a hang, if lost
            return await ticking
        finally:
            loop.remove_signal_handler(signal.SIGUSR1)

    assert run_virtual(flight()) < 3_600_000


def test_a_flight_collects_less_often_and_the_process_settings_come_back() -> None:
    before = gc.get_threshold()
    frozen_before = gc.get_freeze_count()

    async def flight() -> tuple[tuple[int, ...], int]:
        await asyncio.sleep(1.0)
        return gc.get_threshold(), gc.get_freeze_count()

    inside, frozen_inside = run_virtual(flight())
    assert inside == (max(YOUNG_THRESHOLD, before[0]), *before[1:])
    assert frozen_inside > frozen_before
    assert gc.get_threshold() == before and gc.get_freeze_count() == frozen_before
    with fewer_collections():  # nested blocks share one policy; the outer one restores
        with fewer_collections():
            assert gc.get_threshold()[0] == max(YOUNG_THRESHOLD, before[0])
        assert gc.get_threshold()[0] == max(YOUNG_THRESHOLD, before[0])
    assert gc.get_threshold() == before and gc.get_freeze_count() == frozen_before
