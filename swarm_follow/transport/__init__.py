"""Broadcast transport for state packets: UDP broadcast/multicast (:mod:`.udp`) and an in-memory lossy,
latent twin for virtual-time runs (:mod:`.memory`), behind one publisher/subscriber API (:mod:`.base`).
Design notes (address kinds, socket options, the memory bus's loss model): ``docs/design/transport.md``.
"""

from swarm_follow.transport.base import (
    DEFAULT_MULTICAST_INTERFACE,
    DEFAULT_QUEUE_SIZE,
    DEFAULT_SIM_BROADCAST,
    Datagram,
    Publisher,
    Subscriber,
    TransportClosed,
    is_multicast,
    parse_endpoint,
)
from swarm_follow.transport.memory import BurstLoss, BusStats, MemoryBus, MemoryPublisher, MemorySubscriber
from swarm_follow.transport.udp import UdpPublisher, UdpSubscriber

__all__ = [
    "DEFAULT_MULTICAST_INTERFACE",
    "DEFAULT_QUEUE_SIZE",
    "DEFAULT_SIM_BROADCAST",
    "BurstLoss",
    "BusStats",
    "Datagram",
    "MemoryBus",
    "MemoryPublisher",
    "MemorySubscriber",
    "Publisher",
    "Subscriber",
    "TransportClosed",
    "UdpPublisher",
    "UdpSubscriber",
    "is_multicast",
    "parse_endpoint",
]
