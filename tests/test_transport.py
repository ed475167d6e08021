"""Tests of swarm_follow.transport: endpoints, UDP broadcast/multicast fan-out (sockets and processes),
and the MemoryBus model (loss, duplication, latency/jitter, reordering, outages, determinism) in virtual
time. All network traffic stays on loopback."""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
import struct
import sys
import textwrap
from pathlib import Path

import pytest

from swarm_follow.transport import (
    DEFAULT_SIM_BROADCAST,
    BurstLoss,
    Datagram,
    MemoryBus,
    Publisher,
    Subscriber,
    TransportClosed,
    UdpPublisher,
    UdpSubscriber,
    is_multicast,
    parse_endpoint,
)
from swarm_follow.vtime import run_virtual
from tests.helpers import free_udp_port

ROOT = Path(__file__).resolve().parents[1]
MULTICAST_GROUP = "239.255.14.50"


# ------------------------------------------------------------------------------------------ endpoints


def test_parse_endpoint_good() -> None:
    assert parse_endpoint(DEFAULT_SIM_BROADCAST) == ("127.255.255.255", 14650)
    assert parse_endpoint(" 239.255.14.50:1 ") == ("239.255.14.50", 1)
    assert parse_endpoint("0.0.0.0:65535") == ("0.0.0.0", 65535)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("", "ADDR:PORT"),
        ("127.0.0.1", "ADDR:PORT"),
        (":14650", "ADDR:PORT"),
        ("127.0.0.1:", "ADDR:PORT"),
        ("localhost:14650", "not an IPv4"),
        ("300.1.1.1:14650", "not an IPv4"),
        ("127.0.0.1:0", "out of range"),
        ("127.0.0.1:65536", "out of range"),
        ("127.0.0.1:-5", "not a number"),
        ("127.0.0.1:http", "not a number"),
        ("127.0.0.1:1:2", "not an IPv4"),
    ],
)
def test_parse_endpoint_bad(spec: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_endpoint(spec)


def test_parse_endpoint_non_string() -> None:
    with pytest.raises(ValueError, match="string"):
        parse_endpoint(14650)  # type: ignore[arg-type]


def test_is_multicast() -> None:
    assert is_multicast("239.1.2.3") and is_multicast("224.0.0.1")
    assert not is_multicast("127.255.255.255") and not is_multicast("192.168.1.255")


# ------------------------------------------------------------------------------------- UDP broadcast


async def collect(subscriber: UdpSubscriber, count: int, timeout_s: float = 5.0) -> list[Datagram]:
    received: list[Datagram] = []

    async def run() -> None:
        async for datagram in subscriber:
            received.append(datagram)
            if len(received) == count:
                return

    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(run(), timeout_s)
    return received


async def test_six_sockets_on_one_port_all_get_every_broadcast() -> None:
    port = free_udp_port()
    spec = f"127.255.255.255:{port}"
    subscribers = [UdpSubscriber(spec) for _ in range(6)]
    publisher = UdpPublisher(spec)
    try:
        assert all(sub.local_address == ("0.0.0.0", port) for sub in subscribers)
        payloads = [b"packet-%03d" % i for i in range(100)]
        tasks = [asyncio.create_task(collect(sub, len(payloads))) for sub in subscribers]
        for i, payload in enumerate(payloads):
            publisher.publish(payload)
            if i % 10 == 9:
                await asyncio.sleep(0.001)
        results = await asyncio.gather(*tasks)
        for received in results:
            assert [d.data for d in received] == payloads
            assert all(d.source[0] == "127.0.0.1" for d in received)
            times = [d.recv_time_s for d in received]
            assert times == sorted(times)
        assert publisher.sent == 100 and publisher.send_errors == 0
        assert all(sub.queue_drops == 0 for sub in subscribers)
    finally:
        publisher.close()
        for sub in subscribers:
            sub.close()


SUBPROCESS_SCRIPT = textwrap.dedent(
    """
    import asyncio, sys
    from swarm_follow.transport import UdpSubscriber

    async def main(spec, count):
        sub = UdpSubscriber(spec)
        print("READY", flush=True)
        got = []
        async def run():
            async for datagram in sub:
                got.append(datagram.data.decode())
                if len(got) == count:
                    return
        try:
            await asyncio.wait_for(run(), 10)
        except TimeoutError:
            pass
        print("GOT", len(got), ",".join(got), flush=True)
        sub.close()

    asyncio.run(main(sys.argv[1], int(sys.argv[2])))
    """
)


async def test_three_processes_all_get_every_broadcast() -> None:
    port = free_udp_port()
    spec = f"127.255.255.255:{port}"
    count = 50
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [
        await asyncio.create_subprocess_exec(
            sys.executable,
            "-c",
            SUBPROCESS_SCRIPT,
            spec,
            str(count),
            stdout=asyncio.subprocess.PIPE,
            env=env,
        )
        for _ in range(3)
    ]
    try:
        for proc in procs:
            assert proc.stdout is not None
            line = await asyncio.wait_for(proc.stdout.readline(), 20)
            assert line.strip() == b"READY"
        with UdpPublisher(spec) as publisher:
            for i in range(count):
                publisher.publish(str(i).encode())
                await asyncio.sleep(0.002)
        expected = ",".join(str(i) for i in range(count))
        for proc in procs:
            assert proc.stdout is not None
            out = (await asyncio.wait_for(proc.stdout.read(), 20)).decode().split()
            assert out == ["GOT", str(count), expected]
            assert await proc.wait() == 0
    finally:
        for proc in procs:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()


async def test_unicast_to_subscriber_address() -> None:
    port = free_udp_port()
    with UdpSubscriber(f"127.0.0.1:{port}") as sub, UdpPublisher(f"127.0.0.1:{port}") as pub:
        assert sub.local_address == ("127.0.0.1", port)
        pub.publish(b"hello")
        datagram = await asyncio.wait_for(sub.recv(), 5)
        assert datagram.data == b"hello"


async def test_publish_never_raises_on_os_error() -> None:
    port = free_udp_port()
    with UdpPublisher(f"127.255.255.255:{port}") as pub:
        pub.publish(b"x" * 70_000)  # larger than any UDP datagram: EMSGSIZE
        assert pub.send_errors == 1 and pub.sent == 0
        assert isinstance(pub.last_error, OSError)
        pub.publish(b"ok")
        assert pub.sent == 1
    with pytest.raises(TransportClosed):
        pub.publish(b"after close")


async def test_udp_queue_drops_oldest() -> None:
    port = free_udp_port()
    spec = f"127.255.255.255:{port}"
    with UdpSubscriber(spec, queue_size=4) as sub, UdpPublisher(spec) as pub:
        for i in range(10):
            pub.publish(bytes([i]))
        await asyncio.sleep(0.2)  # let the reader callback run; nobody consumes
        assert sub.queue_drops == 6 and sub.pending == 4
        assert [(await sub.recv()).data for _ in range(4)] == [bytes([i]) for i in range(6, 10)]


async def test_a_polled_subscriber_gives_each_datagram_its_arrival_time_and_is_never_woken() -> None:
    """poll() reads what came since the last call, oldest first, each stamped with when the kernel received
    it, not when it was read; from then on a datagram no longer wakes the loop (recv() is refused)."""
    port = free_udp_port()
    spec = f"127.255.255.255:{port}"
    loop = asyncio.get_running_loop()
    with UdpSubscriber(spec) as sub, UdpPublisher(spec) as pub:
        pub.publish(b"before")
        await asyncio.sleep(0.05)  # the reader still attached: it queues this one
        assert sub.poll()[0].data == b"before"
        assert sub.poll() == []
        sent_s = []
        for i in range(3):
            sent_s.append(loop.time())
            pub.publish(bytes([i]))
            await asyncio.sleep(0.1)
        assert sub.pending == 0  # no reader any more: nothing read them between the polls
        polled_s = loop.time()
        datagrams = sub.poll()
        assert [d.data for d in datagrams] == [b"\x00", b"\x01", b"\x02"]
        for datagram, sent in zip(datagrams, sent_s, strict=True):
            assert sent - 0.002 <= datagram.recv_time_s <= sent + 0.05  # the kernel's stamp
        assert datagrams[0].recv_time_s < polled_s - 0.2
        assert sub.received == 4 and sub.queue_drops == 0
        with pytest.raises(RuntimeError, match="poll"):
            await sub.recv()
    with pytest.raises(TransportClosed):
        sub.poll()


def test_a_polled_memory_subscriber_keeps_the_bus_times() -> None:
    async def main() -> list[tuple[bytes, float]]:
        bus = MemoryBus(latency_s=0.03)
        sub = bus.subscriber()
        pub = bus.publisher()
        loop = asyncio.get_running_loop()
        start_s = loop.time()
        pub.publish(b"a")
        await asyncio.sleep(0.01)
        assert sub.poll() == []  # not delivered yet
        await asyncio.sleep(0.01)
        pub.publish(b"b")
        await asyncio.sleep(0.1)
        polled = [(d.data, d.recv_time_s - start_s) for d in sub.poll()]
        sub.close()
        with pytest.raises(TransportClosed):
            sub.poll()
        return polled

    (a, b) = run_virtual(main())
    assert a == (b"a", pytest.approx(0.03)) and b == (b"b", pytest.approx(0.05))


async def test_close_ends_iteration_and_recv() -> None:
    port = free_udp_port()
    sub = UdpSubscriber(f"127.255.255.255:{port}")
    items: list[Datagram] = []

    async def consume() -> None:
        async for datagram in sub:
            items.append(datagram)

    task = asyncio.create_task(consume())
    await asyncio.sleep(0.01)
    sub.close()
    await asyncio.wait_for(task, 2)
    assert items == []
    with pytest.raises(TransportClosed):
        await sub.recv()
    sub.close()  # idempotent


def test_subscriber_built_outside_a_loop_attaches_on_first_recv() -> None:
    port = free_udp_port()
    spec = f"127.255.255.255:{port}"
    sub = UdpSubscriber(spec)
    with UdpPublisher(spec) as pub:
        pub.publish(b"buffered by the kernel")

    async def main() -> bytes:
        return (await asyncio.wait_for(sub.recv(), 5)).data

    try:
        assert asyncio.run(main()) == b"buffered by the kernel"
    finally:
        sub.close()


# ------------------------------------------------------------------------------------- UDP multicast


def loopback_multicast_problem() -> str | None:
    """None if multicast to MULTICAST_GROUP loops back on 127.0.0.1 here, else the reason it does not."""
    port = free_udp_port()
    try:
        with (
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx,
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx,
        ):
            rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            rx.bind((MULTICAST_GROUP, port))
            rx.setsockopt(
                socket.IPPROTO_IP,
                socket.IP_ADD_MEMBERSHIP,
                socket.inet_aton(MULTICAST_GROUP) + socket.inet_aton("127.0.0.1"),
            )
            rx.settimeout(1.0)
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
            tx.sendto(b"probe", (MULTICAST_GROUP, port))
            rx.recvfrom(100)
    except OSError as exc:
        return f"loopback has no working multicast route here ({exc})"
    return None


async def test_multicast_loopback_fan_out() -> None:
    problem = loopback_multicast_problem()
    if problem:
        pytest.skip(problem)
    port = free_udp_port()
    spec = f"{MULTICAST_GROUP}:{port}"
    subscribers = [UdpSubscriber(spec) for _ in range(3)]
    other_port_sub = UdpSubscriber(f"239.255.14.51:{port}")  # another group, same port: must get nothing
    try:
        assert all(sub.multicast and sub.local_address == (MULTICAST_GROUP, port) for sub in subscribers)
        with UdpPublisher(spec) as pub:
            assert pub.multicast
            tasks = [asyncio.create_task(collect(sub, 30)) for sub in subscribers]
            for i in range(30):
                pub.publish(b"m%d" % i)
                await asyncio.sleep(0.001)
            results = await asyncio.gather(*tasks)
        for received in results:
            assert [d.data for d in received] == [b"m%d" % i for i in range(30)]
        await asyncio.sleep(0.05)
        assert other_port_sub.pending == 0
    finally:
        other_port_sub.close()
        for sub in subscribers:
            sub.close()


def test_multicast_publisher_socket_options() -> None:
    with UdpPublisher(f"{MULTICAST_GROUP}:{free_udp_port()}") as pub:
        sock = pub._sock
        assert sock is not None
        assert sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL) == 1
        assert sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP) == 1
    with UdpPublisher(DEFAULT_SIM_BROADCAST) as pub:
        assert pub._sock is not None and pub._sock.getsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST) == 1


# ----------------------------------------------------------------------------------------- MemoryBus

STAMP = struct.Struct("<Id")  # index, loop time at publication


async def run_bus(
    bus: MemoryBus,
    *,
    n_packets: int,
    period_s: float,
    n_subscribers: int = 1,
    drain_s: float = 5.0,
) -> list[list[tuple[int, float, float]]]:
    """Publish n_packets every period_s; return per subscriber [(index, sent_s, recv_s)] in arrival order."""
    subs = [bus.subscriber(queue_size=100_000) for _ in range(n_subscribers)]
    pub = bus.publisher()
    loop = asyncio.get_running_loop()
    for i in range(n_packets):
        pub.publish(STAMP.pack(i, loop.time()))
        await asyncio.sleep(period_s)
    await asyncio.sleep(drain_s)
    results = []
    for sub in subs:
        rows = []
        while sub.pending:
            datagram = await sub.recv()
            index, sent_s = STAMP.unpack(datagram.data)
            assert datagram.source == ("memory", 0)
            rows.append((index, sent_s, datagram.recv_time_s))
        results.append(rows)
    return results


def inversions(rows: list[tuple[int, float, float]]) -> int:
    """Arrivals whose index is lower than an index that arrived before them."""
    highest, count = -1, 0
    for index, _, _ in rows:
        if index < highest:
            count += 1
        highest = max(highest, index)
    return count


def test_memory_bus_perfect_link_delivers_everything_in_order_at_once() -> None:
    bus = MemoryBus()
    (rows_a, rows_b) = run_virtual(run_bus(bus, n_packets=200, period_s=0.1, n_subscribers=2))
    for rows in (rows_a, rows_b):
        assert [r[0] for r in rows] == list(range(200))
        assert all(recv == sent for _, sent, recv in rows)
    assert bus.stats.published == 200 and bus.stats.delivered == 400


def test_memory_bus_loss_and_duplication_statistics() -> None:
    n, subs = 4000, 3
    bus = MemoryBus(loss=0.2, duplicate=0.1, seed=7)
    results = run_virtual(run_bus(bus, n_packets=n, period_s=0.01, n_subscribers=subs))
    for rows in results:
        indices = [r[0] for r in rows]
        unique = set(indices)
        survived = len(unique) / n
        duplicated = (len(indices) - len(unique)) / len(unique)
        assert survived == pytest.approx(0.8, abs=0.025)
        assert duplicated == pytest.approx(0.1, abs=0.02)
    stats = bus.stats
    assert stats.offered == n * subs
    assert stats.dropped_loss + stats.delivered - stats.duplicated == n * subs
    # Loss is per subscriber: the subscribers lose different packets.
    sets = [{r[0] for r in rows} for rows in results]
    assert sets[0] != sets[1] != sets[2]


def test_memory_bus_latency_and_jitter_bounds() -> None:
    latency_s, jitter_s = 0.05, 0.02
    bus = MemoryBus(latency_s=latency_s, jitter_s=jitter_s, seed=3)
    (rows,) = run_virtual(run_bus(bus, n_packets=2000, period_s=0.05))
    delays = [recv - sent for _, sent, recv in rows]
    assert len(delays) == 2000
    assert min(delays) >= latency_s - 1e-9
    assert max(delays) <= latency_s + jitter_s + 1e-9
    mean = sum(delays) / len(delays)
    assert mean == pytest.approx(latency_s + jitter_s / 2, abs=0.001)
    assert max(delays) - min(delays) > 0.9 * jitter_s  # the jitter range is actually used
    assert inversions(rows) == 0  # jitter 20 ms < period 50 ms: no reordering


def test_memory_bus_fixed_latency_is_exact_and_ordered() -> None:
    bus = MemoryBus(latency_s=0.123)
    (rows,) = run_virtual(run_bus(bus, n_packets=300, period_s=0.001))
    assert [r[0] for r in rows] == list(range(300))
    assert all(abs(recv - sent - 0.123) < 1e-9 for _, sent, recv in rows)


def test_memory_bus_reorders_when_jitter_exceeds_period() -> None:
    bus = MemoryBus(jitter_s=0.05, seed=1)
    (rows,) = run_virtual(run_bus(bus, n_packets=1000, period_s=0.01))
    assert sorted(r[0] for r in rows) == list(range(1000))  # nothing lost
    assert inversions(rows) > 200


def test_memory_bus_reorder_probability() -> None:
    bus = MemoryBus(reorder=0.05, reorder_delay_s=0.2, seed=11)
    (rows,) = run_virtual(run_bus(bus, n_packets=4000, period_s=0.01))
    held = [r for r in rows if r[2] - r[1] > 0.1]
    assert len(held) / 4000 == pytest.approx(0.05, abs=0.01)
    assert all(abs(recv - sent - 0.2) < 1e-9 for _, sent, recv in held)
    assert inversions(rows) == pytest.approx(len(held), abs=5)  # each held packet arrives late
    assert bus.stats.reordered == len(held)


def test_memory_bus_silence_windows() -> None:
    bus = MemoryBus(seed=0)
    bus.silence(2.05, 1.5)  # boundaries between publications (every 0.1 s): 15 packets
    bus.silence(10.05, 0.5)  # 5 packets
    (rows,) = run_virtual(run_bus(bus, n_packets=200, period_s=0.1))
    sent_times = [sent for _, sent, _ in rows]
    assert not any(2.05 <= t < 3.55 or 10.05 <= t < 10.55 for t in sent_times)
    assert any(2.0 <= t < 2.05 for t in sent_times) and any(3.55 <= t < 3.65 for t in sent_times)
    assert len(rows) == 200 - 15 - 5
    assert bus.stats.dropped_silence == 20
    assert bus.is_silent(2.05) and bus.is_silent(3.5) and not bus.is_silent(3.55)


def test_memory_bus_drop_predicate_per_subscriber() -> None:
    def drop(data: bytes, subscriber_index: int, now_s: float) -> bool:
        index = STAMP.unpack(data)[0]
        return subscriber_index == 0 and index % 2 == 1

    bus = MemoryBus(drop_predicate=drop)
    rows_0, rows_1 = run_virtual(run_bus(bus, n_packets=100, period_s=0.1, n_subscribers=2))
    assert [r[0] for r in rows_0] == list(range(0, 100, 2))
    assert [r[0] for r in rows_1] == list(range(100))
    assert bus.stats.dropped_predicate == 50


def test_memory_bus_burst_loss() -> None:
    burst = BurstLoss(p_enter=0.02, p_exit=0.2)
    bus = MemoryBus(burst_loss=burst, seed=5)
    n = 20_000
    (rows,) = run_virtual(run_bus(bus, n_packets=n, period_s=0.001))
    received = {r[0] for r in rows}
    lost = [i not in received for i in range(n)]
    assert sum(lost) / n == pytest.approx(burst.mean_loss, abs=0.02)  # 0.0909
    bursts = []
    run = 0
    for is_lost in lost:
        if is_lost:
            run += 1
        elif run:
            bursts.append(run)
            run = 0
    assert sum(bursts) / len(bursts) == pytest.approx(1 / burst.p_exit, rel=0.15)  # mean burst 5 packets


def test_memory_bus_is_deterministic_for_a_seed() -> None:
    def once(seed: int) -> list[list[tuple[int, float, float]]]:
        bus = MemoryBus(latency_s=0.02, jitter_s=0.03, loss=0.1, duplicate=0.05, reorder=0.02, seed=seed)
        return run_virtual(run_bus(bus, n_packets=500, period_s=0.01, n_subscribers=2))

    assert once(42) == once(42)
    assert once(42) != once(43)


def test_memory_bus_queue_overflow_drops_oldest() -> None:
    async def main() -> None:
        bus = MemoryBus()
        sub = bus.subscriber(queue_size=5)
        pub = bus.publisher()
        for i in range(20):
            pub.publish(bytes([i]))
        await asyncio.sleep(0)
        await asyncio.sleep(0)
        assert sub.queue_drops == 15 and sub.received == 20
        assert [(await sub.recv()).data for _ in range(5)] == [bytes([i]) for i in range(15, 20)]

    run_virtual(main())


def test_memory_bus_close_and_late_subscriber() -> None:
    async def main() -> None:
        bus = MemoryBus(latency_s=0.1)
        pub = bus.publisher()
        early = bus.subscriber()
        pub.publish(b"one")
        late = bus.subscriber()  # only gets what is published after it joined
        pub.publish(b"two")
        received = []

        async def consume() -> None:
            async for datagram in early:
                received.append(datagram.data)

        task = asyncio.create_task(consume())
        await asyncio.sleep(0.5)
        assert received == [b"one", b"two"]
        assert (await late.recv()).data == b"two" and late.pending == 0
        early.close()
        await task
        assert bus.subscribers == 1
        pub.publish(b"three")  # to the late subscriber only
        await asyncio.sleep(0.5)
        assert (await late.recv()).data == b"three"
        pub.close()
        with pytest.raises(TransportClosed):
            pub.publish(b"four")

    run_virtual(main())


def test_memory_bus_recv_waits_in_virtual_time() -> None:
    async def main() -> float:
        bus = MemoryBus(latency_s=2.5)
        sub = bus.subscriber()
        bus.publisher().publish(b"x")
        datagram = await sub.recv()
        return datagram.recv_time_s

    assert run_virtual(main()) == pytest.approx(2.5, abs=1e-9)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"loss": 1.5},
        {"duplicate": -0.1},
        {"reorder": float("nan")},
        {"latency_s": -1.0},
        {"jitter_s": float("inf")},
    ],
)
def test_memory_bus_bad_parameters(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        MemoryBus(**kwargs)  # type: ignore[arg-type]


def test_burst_loss_bad_parameters() -> None:
    with pytest.raises(ValueError, match="p_exit"):
        BurstLoss(p_enter=0.1, p_exit=0.0)
    with pytest.raises(ValueError, match="probability"):
        BurstLoss(p_enter=2.0, p_exit=0.5)


def test_memory_bus_silence_bad_window() -> None:
    with pytest.raises(ValueError):
        MemoryBus().silence(0.0, -1.0)


def test_both_kinds_satisfy_the_protocols() -> None:
    async def main() -> None:
        bus = MemoryBus()
        port = free_udp_port()
        pairs: list[tuple[Publisher, Subscriber]] = [
            (bus.publisher(), bus.subscriber()),
            (UdpPublisher(f"127.255.255.255:{port}"), UdpSubscriber(f"127.255.255.255:{port}")),
        ]
        for pub, sub in pairs:
            pub.publish(b"same api")
            datagram = await asyncio.wait_for(sub.recv(), 5)
            assert datagram.data == b"same api" and pub.send_errors == 0 and sub.queue_drops == 0
            pub.close()
            sub.close()

    asyncio.run(main())
