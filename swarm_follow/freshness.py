"""Replay protection of authenticated state packets: the stamps a node sends, the stamps it has accepted.

Modelled on MAVLink 2 signing, whose 48-bit timestamp (10 µs units since 2015) rises strictly per sender
for a key's whole lifetime, from GPS time when there is a fix and from a stored value otherwise, and whose
receivers refuse a packet not newer than the last one accepted from that sender.

Sender (:meth:`NodeFreshness.next_stamp_us`): a tagged packet's ``utc_us`` is
``max(time source, previous stamp + 1)`` in µs since the Unix epoch. The time source is the host's UTC
clock when it is plausible (after :data:`PLAUSIBLE_UTC_US`, 2025-01-01: a companion computer without a
real-time clock boots in 1970 until NTP or the GPS sets it), else the vehicle's GPS time
(``SYSTEM_TIME.time_unix_usec``) when it has one, else nothing: then the stamp is a counter, +1 µs per packet,
from the stored value. The stored value is a lease: before a stamp passes it, the node writes
``stamp + lease_s`` (1 s) to its state file, so after a restart (or a reboot, or a clock set back) it
starts above every stamp it ever sent, with at most one write per ``lease_s``.

Receiver (:meth:`NodeFreshness.remembered`, :meth:`NodeFreshness.save_if_due`): the last accepted stamp per
``(sysid, role)``, written at most every ``save_interval_s`` (1 s). A restarted receiver starts from what it
wrote plus ``2 × save_interval_s`` (stamps accepted after the last write are covered: a genuine sender is
seconds further on by the time a node has restarted), so a restart is no exemption: a recording is refused
however long ago it was made.

The state file (JSON, one per node: ``<role>-<sysid>.json`` in the state folder) is bound to the key (a
fingerprint): a new key starts a new lifetime. It is written atomically (temporary file, fsync, rename). A
node that cannot read it refuses to start (:class:`FreshnessError`); a write failure in flight is logged
and counted, never fatal. With ``path=None`` (virtual-time runs) everything stays in memory.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path

from swarm_follow.runlog.writing import prove_writable

log = logging.getLogger("swarm_follow.freshness")

PLAUSIBLE_UTC_US = 1_735_689_600_000_000
"""2025-01-01T00:00:00Z: a host clock before this is unset, not UTC."""
STATE_VERSION = 1


class FreshnessError(ValueError):
    """The replay-protection state cannot be read or written (the node must not start)."""


def key_id(key: bytes) -> str:
    """A short fingerprint of the key (never the key): the state file belongs to one key."""
    return hashlib.sha256(b"swarm-follow freshness\0" + key).hexdigest()[:16]


def wall_clock_us() -> int:
    return int(time.time() * 1e6)


def state_path(state_dir: Path, role: str, sysid: int) -> Path:
    """Where a node of ``role`` with vehicle ``sysid`` keeps its state."""
    return Path(state_dir) / f"{role}-{int(sysid)}.json"


def check_state_dir(state_dir: Path) -> None:
    """Create the folder if needed and prove it writable; :class:`FreshnessError` otherwise."""
    state_dir = Path(state_dir)
    try:
        prove_writable(state_dir)
    except OSError as exc:
        raise FreshnessError(
            f"replay-protection state folder {os.fspath(state_dir)!r} is not writable: {exc.strerror or exc}"
        ) from None


class NodeFreshness:
    """One node's replay-protection memory (see the module docstring)."""

    def __init__(
        self,
        path: Path | None,
        key: bytes | None = None,
        *,
        clock_us: Callable[[], int] = wall_clock_us,
        gps_time_us: Callable[[], int | None] | None = None,
        lease_s: float = 1.0,
        save_interval_s: float = 1.0,
    ) -> None:
        for name, value in (("lease_s", lease_s), ("save_interval_s", save_interval_s)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0, got {value!r}")
        self.path = Path(path) if path is not None else None
        self.key_id = key_id(key) if key is not None else None
        self.clock_us = clock_us
        self.gps_time_us = gps_time_us
        self.lease_us = int(lease_s * 1e6)
        self.save_interval_us = int(save_interval_s * 1e6)
        self.write_errors = 0
        self.writes = 0
        self.source = "utc"
        """Where the latest stamp came from: ``utc`` (host clock), ``gps`` (vehicle) or ``counter``."""
        self._last_stamp_us = 0
        self._lease_until_us = 0
        self._accepted: dict[tuple[int, int], int] = {}
        self._last_save_us: int | None = None
        if self.path is not None:
            self._load()

    def _load(self) -> None:
        assert self.path is not None
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return
        except OSError as exc:
            raise FreshnessError(
                f"cannot read state file {os.fspath(self.path)!r}: {exc.strerror or exc}"
            ) from None
        try:
            data = json.loads(text)
            if data.get("key_id") != self.key_id:
                log.info("state file %s belongs to another key: starting a new key lifetime", self.path)
                return
            sent_us = int(data["sent_us"])
            accepted = {
                (int(k.split("/")[0]), int(k.split("/")[1])): int(v) for k, v in data["accepted"].items()
            }
        except (ValueError, KeyError, TypeError, AttributeError, IndexError):
            raise FreshnessError(
                f"state file {os.fspath(self.path)!r} is corrupt; it protects against replays: move it away "
                "only if you also change the key"
            ) from None
        self._last_stamp_us = self._lease_until_us = max(0, sent_us)
        margin_us = 2 * self.save_interval_us
        self._accepted = {key: stamp + margin_us for key, stamp in accepted.items()}

    # ---------------------------------------------------------------------------------------- sender
    def _time_us(self) -> int | None:
        now_us = self.clock_us()
        if now_us >= PLAUSIBLE_UTC_US:
            self.source = "utc"
            return now_us
        gps_us = self.gps_time_us() if self.gps_time_us is not None else None
        if gps_us is not None and gps_us >= PLAUSIBLE_UTC_US:
            self.source = "gps"
            return gps_us
        self.source = "counter"
        return None

    def next_stamp_us(self) -> int:
        """The stamp of the next packet: strictly above every stamp this node (and key) ever sent."""
        source_us = self._time_us()
        stamp_us = max(source_us or 0, self._last_stamp_us + 1)
        if stamp_us > self._lease_until_us:
            self._lease_until_us = stamp_us + self.lease_us
            self._write()
        self._last_stamp_us = stamp_us
        return stamp_us

    # -------------------------------------------------------------------------------------- receiver
    def remembered(self) -> dict[tuple[int, int], int]:
        """The stamp floor per ``(sysid, role)`` a restarted receiver starts from."""
        return dict(self._accepted)

    def save_if_due(
        self, stamps: Callable[[], Mapping[tuple[int, int], int]], *, force: bool = False
    ) -> None:
        """Remember the receiver's accepted stamps (``stamps()``; written at most every ``save_interval_s``)."""
        now_us = self.clock_us()
        if (
            not force
            and self._last_save_us is not None
            and now_us - self._last_save_us < self.save_interval_us
        ):
            return
        self._last_save_us = now_us
        for key, stamp in stamps().items():
            self._accepted[key] = max(stamp, self._accepted.get(key, 0))
        self._write()

    def _write(self) -> None:
        if self.path is None:
            return
        data = {
            "version": STATE_VERSION,
            "key_id": self.key_id,
            "sent_us": self._lease_until_us,
            "accepted": {f"{sysid}/{role}": stamp for (sysid, role), stamp in sorted(self._accepted.items())},
        }
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            with open(tmp, "w") as handle:
                json.dump(data, handle)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(tmp, self.path)
            self.writes += 1
        except OSError as exc:
            self.write_errors += 1
            if self.write_errors in (1, 10, 100) or self.write_errors % 1000 == 0:
                log.warning("cannot write state file %s (%d failures): %s", self.path, self.write_errors, exc)
            with contextlib.suppress(OSError):
                tmp.unlink()
