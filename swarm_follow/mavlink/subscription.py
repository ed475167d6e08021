"""The MAVLink link's queues: a :class:`Subscription` holds the matching messages until a waiter takes them,
and :class:`Received` is a message with the loop-clock time it arrived."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_follow.mavlink.errors import LinkClosed, MAVLinkMessage


@dataclass(frozen=True)
class Received:
    """A message with its receive time on the loop clock."""

    msg: MAVLinkMessage
    received_s: float


CLOSED = object()


class Subscription:
    """Matching messages of some types, queued (oldest dropped when full) until taken."""

    def __init__(self, types: tuple[str, ...], predicate: Callable[[Any], bool] | None, maxsize: int) -> None:
        self.types = types
        self.predicate = predicate
        self.queue: asyncio.Queue[Any] = asyncio.Queue(maxsize=maxsize)

    def offer(self, item: object) -> None:
        if self.queue.full():
            self.queue.get_nowait()
        self.queue.put_nowait(item)

    async def get(self, timeout_s: float | None) -> MAVLinkMessage:
        """The next matching message; ``TimeoutError`` after ``timeout_s``; :class:`LinkClosed` on close."""
        if timeout_s is None:
            item = await self.queue.get()
        else:
            async with asyncio.timeout(timeout_s):
                item = await self.queue.get()
        if item is CLOSED:
            self.queue.put_nowait(CLOSED)  # keep later gets failing too
            raise LinkClosed("MAVLink link closed")
        assert isinstance(item, mavlink.MAVLink_message)
        return item
