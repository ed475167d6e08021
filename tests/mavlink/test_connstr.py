"""Connection strings: parsing, clear errors, and real loopback TCP/UDP and pty serial streams."""

from __future__ import annotations

import asyncio
import os
import socket

import pytest

from swarm_follow.mavlink.connection import ConnectionClosed, DatagramStream, SerialStream
from swarm_follow.mavlink.connstr import (
    ConnectionSpec,
    ConnectionStringError,
    open_connection,
    parse_connection,
)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("tcp:127.0.0.1:5760", ConnectionSpec("tcp", "127.0.0.1", 5760)),
        ("tcpin:0.0.0.0:5770", ConnectionSpec("tcpin", "0.0.0.0", 5770)),
        ("udpin:0.0.0.0:14550", ConnectionSpec("udpin", "0.0.0.0", 14550)),
        ("udp:127.0.0.1:14551", ConnectionSpec("udpin", "127.0.0.1", 14551)),
        ("udpout:localhost:14552", ConnectionSpec("udpout", "localhost", 14552)),
        ("UDPOUT:127.0.0.1:1", ConnectionSpec("udpout", "127.0.0.1", 1)),
        ("tcp:[::1]:5760", ConnectionSpec("tcp", "::1", 5760)),
        ("/dev/ttyUSB0", ConnectionSpec("serial", device="/dev/ttyUSB0")),
        ("/dev/ttyUSB0,115200", ConnectionSpec("serial", device="/dev/ttyUSB0", baud=115200)),
        ("/dev/ttyACM0:921600", ConnectionSpec("serial", device="/dev/ttyACM0", baud=921600)),
        (
            "/dev/serial/by-id/usb-ArduPilot_fmuv3-if00,57600",
            ConnectionSpec("serial", device="/dev/serial/by-id/usb-ArduPilot_fmuv3-if00", baud=57600),
        ),
        ("serial:/dev/ttyS1:38400", ConnectionSpec("serial", device="/dev/ttyS1", baud=38400)),
        ("COM3,57600", ConnectionSpec("serial", device="COM3", baud=57600)),
    ],
)
def test_parse_accepts_pymavlink_forms(text: str, expected: ConnectionSpec) -> None:
    spec = parse_connection(text)
    assert (spec.kind, spec.host, spec.port, spec.device, spec.baud) == (
        expected.kind,
        expected.host,
        expected.port,
        expected.device,
        expected.baud,
    )
    assert spec.text == text


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("", "empty"),
        ("tcp:127.0.0.1", "HOST:PORT"),
        ("tcp::5760", "host is empty"),
        ("tcp:127.0.0.1:port", "not a number"),
        ("udpin:0.0.0.0:70000", "outside 1..65535"),
        ("udpin:0.0.0.0:0", "outside 1..65535"),
        ("http:example.org:80", "unknown scheme 'http'"),
        ("localhost", "expected tcp:HOST:PORT"),
        ("/dev/ttyUSB0,fast", "baud rate 'fast'"),
        ("/dev/ttyUSB0,0", "baud rate '0'"),
        ("tcp:::1:5760", "IPv6"),
        ("tcp:[::1]5760", "IPv6"),
    ],
)
def test_parse_rejects_with_clear_message(text: str, problem: str) -> None:
    with pytest.raises(ConnectionStringError) as info:
        parse_connection(text)
    assert isinstance(info.value, ValueError)
    assert repr(text) in str(info.value)
    assert problem in str(info.value)


def test_spec_str_round_trips() -> None:
    for text in ["tcp:127.0.0.1:5760", "udpout:[::1]:14550", "/dev/ttyUSB0,57600"]:
        assert str(parse_connection(str(parse_connection(text)))) == str(parse_connection(text))


async def test_tcp_retries_until_server_is_up() -> None:
    received: list[bytes] = []
    probe = await asyncio.start_server(lambda r, w: None, "127.0.0.1", 0)
    port = probe.sockets[0].getsockname()[1]
    probe.close()
    await probe.wait_closed()

    async def late_server() -> asyncio.Server:
        await asyncio.sleep(0.3)

        async def on_client(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            received.append(await reader.readexactly(5))
            writer.write(b"world")
            await writer.drain()

        return await asyncio.start_server(on_client, "127.0.0.1", port)

    server_task = asyncio.create_task(late_server())
    stream = await open_connection(f"tcp:127.0.0.1:{port}", connect_timeout_s=5.0, retry_period_s=0.1)
    server = await server_task
    stream.write(b"hello")
    assert await asyncio.wait_for(stream.read(), 2.0) == b"world"
    assert received == [b"hello"]
    stream.close()
    assert stream.closed
    server.close()


async def test_tcp_gives_up_with_clear_error() -> None:
    probe = await asyncio.start_server(lambda r, w: None, "127.0.0.1", 0)
    port = probe.sockets[0].getsockname()[1]
    probe.close()
    await probe.wait_closed()
    with pytest.raises(ConnectionError, match=rf"could not connect to tcp:127.0.0.1:{port} within 0.3 s"):
        await open_connection(f"tcp:127.0.0.1:{port}", connect_timeout_s=0.3, retry_period_s=0.1)


async def test_tcpin_takes_first_client() -> None:
    probe = await asyncio.start_server(lambda r, w: None, "127.0.0.1", 0)
    port = probe.sockets[0].getsockname()[1]
    probe.close()
    await probe.wait_closed()
    accept = asyncio.create_task(open_connection(f"tcpin:127.0.0.1:{port}", connect_timeout_s=5.0))
    await asyncio.sleep(0.05)
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    stream = await accept
    writer.write(b"abc")
    assert await asyncio.wait_for(stream.read(), 2.0) == b"abc"
    stream.write(b"xyz")
    assert await asyncio.wait_for(reader.readexactly(3), 2.0) == b"xyz"
    writer.close()
    with pytest.raises(ConnectionClosed):
        await asyncio.wait_for(stream.read(), 2.0)


async def test_udpin_replies_to_last_sender_and_udpout_sends_to_target() -> None:
    server_stream = await DatagramStream.open(local_addr=("127.0.0.1", 0))
    host, port = server_stream.local_addr
    client_a = await open_connection(f"udpout:{host}:{port}")
    client_b = await open_connection(f"udpout:localhost:{port}")
    server_stream.write(b"nobody yet")  # dropped: no sender known
    client_a.write(b"from a")
    assert await asyncio.wait_for(server_stream.read(), 2.0) == b"from a"
    server_stream.write(b"to a")
    assert await asyncio.wait_for(client_a.read(), 2.0) == b"to a"
    client_b.write(b"from b")
    assert await asyncio.wait_for(server_stream.read(), 2.0) == b"from b"
    server_stream.write(b"to b")
    assert await asyncio.wait_for(client_b.read(), 2.0) == b"to b"
    for s in (server_stream, client_a, client_b):
        s.close()
    with pytest.raises(ConnectionClosed):
        await server_stream.read()
    server_stream.write(b"after close")  # silently dropped


async def test_udpin_string_binds_given_port() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    stream = await open_connection(f"udp:127.0.0.1:{port}")
    assert isinstance(stream, DatagramStream)
    assert stream.local_addr == ("127.0.0.1", port)
    stream.close()


async def test_serial_over_pty() -> None:
    master_fd, slave_fd = os.openpty()
    try:
        device = os.ttyname(slave_fd)
        stream = await open_connection(f"{device},115200")
        assert isinstance(stream, SerialStream)
        payload = bytes(range(256)) * 4
        stream.write(payload)
        got = b""
        loop = asyncio.get_running_loop()
        while len(got) < len(payload):
            got += await asyncio.wait_for(loop.run_in_executor(None, os.read, master_fd, 4096), 2.0)
        assert got == payload  # raw mode: no newline translation or echo
        os.write(master_fd, b"\xfd\x09\x00")
        assert await asyncio.wait_for(stream.read(), 2.0) == b"\xfd\x09\x00"
        stream.close()
        with pytest.raises(ConnectionClosed):
            await stream.read()
    finally:
        os.close(master_fd)
        os.close(slave_fd)


async def test_serial_missing_device_is_oserror() -> None:
    with pytest.raises(OSError, match="/dev/does-not-exist"):
        await open_connection("/dev/does-not-exist", baud=57600)
