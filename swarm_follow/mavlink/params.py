"""The MAVLink parameter protocol, client side: a request (PARAM_REQUEST_READ or PARAM_SET) retransmitted
until the PARAM_VALUE of that name comes (https://mavlink.io/en/services/parameter.html)."""

from __future__ import annotations

import struct
from typing import Any

from swarm_follow.mavlink.errors import MAVLinkMessage, ParamError, Replies, Send

__all__ = ["check_param_name", "exchange", "float32", "is_param"]


def check_param_name(name: str) -> bytes:
    """The name as the 16-byte ``param_id`` field carries it; ``ValueError`` if it cannot."""
    try:
        raw = name.encode("ascii")
    except UnicodeEncodeError:
        raise ValueError(f"parameter name {name!r} is not ASCII") from None
    if not 1 <= len(raw) <= 16:
        raise ValueError(f"parameter name {name!r} must be 1..16 characters")
    return raw


def float32(value: float) -> float:
    """``value`` as a MAVLink REAL32 parameter holds it."""
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


def is_param(name: str) -> Any:
    """A predicate: is this PARAM_VALUE the one of ``name``?"""

    def is_ours(pv: Any) -> bool:
        pid = pv.param_id
        if isinstance(pid, bytes):
            pid = pid.rstrip(b"\0").decode("ascii", "replace")
        return bool(pid == name)

    return is_ours


async def exchange(
    replies: Replies, send: Send, name: str, request: MAVLinkMessage, retries: int, timeout_s: float
) -> float:
    """Send ``request`` until ``replies`` yields a PARAM_VALUE (at most ``retries`` + 1 times); its value."""
    for _ in range(retries + 1):
        send(request)
        try:
            reply = await replies.get(timeout_s)
        except TimeoutError:
            continue
        return float(reply.param_value)
    raise ParamError(
        f"parameter {name!r}: no PARAM_VALUE after {retries + 1} attempts {timeout_s:g} s apart "
        "(no such parameter, or no answer)"
    )
