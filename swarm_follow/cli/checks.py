"""The command line's input checks: every bad input ends in :class:`CliError` (one line ``swarm-follow:
error: ...`` on stderr, exit code 2, nothing started), and the parsers of the options that are not plain
numbers (``NAME=VALUE`` parameters, the formation turn rate, key files, the replay-state folder)."""

from __future__ import annotations

import math
import os
import stat
from pathlib import Path
from typing import NoReturn

EXIT_USAGE = 2
MAX_CONTROL_RATE_HZ = 100.0
"""Fastest follower control loop: ArduCopter's guided setpoints are consumed at its 400 Hz loop, but a
companion computer's link carries far less."""

KEY_FILE_ENV = "SWARM_FOLLOW_KEY_FILE"
"""Environment variable naming the pre-shared key file when ``--key-file`` is not given."""
MAX_KEY_FILE_BYTES = 4096
"""A key file larger than this (4 KiB) is refused."""
MAX_PARAMS_BYTES = 1_000_000
"""A parameters file larger than this is refused before it is read."""


class CliError(Exception):
    """A bad input: reported as one line, exit code 2."""


def fail(message: str) -> NoReturn:
    raise CliError(message)


def parse_turn_rate(text: str) -> float | None:
    """``--formation-turn-rate``: ``auto`` (None: derived), ``inf`` or a number of deg/s (its range is
    checked once, by the configs: ``formation_frame.check_frame_options``)."""
    if text.strip().lower() == "auto":
        return None
    try:
        return float(text)
    except ValueError:
        fail(f"--formation-turn-rate must be auto, inf or a number of deg/s, got {text!r}")


def check_positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        fail(f"{name} must be a positive number, got {value}")


def resolve_master_timeout(master_timeout: float | None, period: float, speedup: float = 1.0) -> float:
    from swarm_follow.runner.settings import check_timing, master_timeout_default_s

    try:
        check_timing(period, master_timeout, speedup)
    except ValueError as exc:
        fail(str(exc))
    return master_timeout_default_s(period, speedup) if master_timeout is None else master_timeout


def load_law_params(controller: str, params_file: Path | None, pairs: list[str] | None) -> dict[str, float]:
    """``--controller-params FILE`` then ``--controller-param NAME=VALUE`` (which wins)."""
    out: dict[str, float] = {}
    if params_file is not None:
        from swarm_follow.core.lawparams import LawParamsError, parse_controller_params

        try:
            out = parse_controller_params(read_params_file(params_file), controller, str(params_file))
        except LawParamsError as exc:
            fail(f"--controller-params: {exc}")
    return {**out, **parse_params("--controller-param", pairs)}


def read_params_file(path: Path) -> str:
    """The text of a law parameters file (parsed by :func:`swarm_follow.core.lawparams.parse_controller_params`).

    Raises :class:`~swarm_follow.core.lawparams.LawParamsError` for a missing/unreadable file, one over
    :data:`MAX_PARAMS_BYTES` or one not UTF-8 text.
    """
    from swarm_follow.core.lawparams import LawParamsError

    try:
        if path.stat().st_size > MAX_PARAMS_BYTES:
            raise LawParamsError(f"{path}: larger than {MAX_PARAMS_BYTES} bytes, not a parameters file")
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise LawParamsError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise LawParamsError(f"{path}: not a UTF-8 text file") from None


def parse_params(option: str, pairs: list[str] | None) -> dict[str, float]:
    """``NAME=VALUE`` options as a dict of numbers."""
    out: dict[str, float] = {}
    for pair in pairs or []:
        name, sep, value = pair.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not sep or not name.strip() or not math.isfinite(number):
            fail(f"{option} takes NAME=NUMBER, got {pair!r}")
        out[name.strip()] = number
    return out


def key_file_path(key_file: Path | None) -> Path | None:
    if key_file is None and os.environ.get(KEY_FILE_ENV):
        return Path(os.environ[KEY_FILE_ENV])
    return key_file


def load_key(key_file: Path | None) -> bytes | None:
    """The key of ``--key-file`` (or ``$SWARM_FOLLOW_KEY_FILE``); None without either."""
    key_file = key_file_path(key_file)
    if key_file is None:
        return None
    from swarm_follow.core.wire import KeyFileError

    try:
        return read_key_file(key_file)
    except KeyFileError as exc:
        fail(f"key file {key_file}: {exc}")


def read_key_file(path: str | os.PathLike[str]) -> bytes:
    """The key a shared key file holds (:func:`swarm_follow.core.wire.key_from_bytes`: hex or raw, ≥ 16 bytes).

    Raises :class:`~swarm_follow.core.wire.KeyFileError` for a missing/unreadable file, anything but a
    regular file (a FIFO would block, ``/dev/zero`` never end), a file over :data:`MAX_KEY_FILE_BYTES` or a
    key too short.
    """
    from swarm_follow.core.wire import KeyFileError, key_from_bytes

    name = os.fspath(path)
    try:
        info = os.stat(path)
        if not stat.S_ISREG(info.st_mode):
            raise KeyFileError(f"key file {name!r} is not a regular file")
        if info.st_size > MAX_KEY_FILE_BYTES:
            raise KeyFileError(
                f"key file {name!r} is {info.st_size} bytes; at most {MAX_KEY_FILE_BYTES} allowed"
            )
        with open(path, "rb") as handle:
            raw = handle.read(MAX_KEY_FILE_BYTES + 1)
    except OSError as exc:
        raise KeyFileError(f"cannot read key file {name!r}: {exc.strerror or exc}") from None
    if len(raw) > MAX_KEY_FILE_BYTES:  # grew after the stat
        raise KeyFileError(f"key file {name!r} is over {MAX_KEY_FILE_BYTES} bytes")
    return key_from_bytes(raw, f"key file {name!r}")


def key_notice(key: bytes | None, broadcast: str, insecure: bool, command: str) -> str | None:
    """Unauthenticated broadcasts are for simulations on loopback; anywhere else they need ``--insecure``.
    Returns the line to print once everything else is checked (None with a key)."""
    if key is not None:
        return None
    from swarm_follow import transport

    address = transport.parse_endpoint(broadcast)[0]
    if address.startswith("127."):
        return (f"swarm-follow {command}: state broadcasts unauthenticated (simulation on loopback {broadcast}; "
                "give --key-file to sign them)")  # fmt: skip
    if insecure:
        return (f"swarm-follow {command}: WARNING: unauthenticated broadcasts on {broadcast} (--insecure): "
                "anyone on that network can steer the swarm")  # fmt: skip
    else:
        fail(f"no key: state broadcasts on {broadcast} would be unauthenticated and anyone on that network could "
             "steer the swarm; give --key-file (or $SWARM_FOLLOW_KEY_FILE), or --insecure")  # fmt: skip


def replay_state_dir(key_file: Path | None, state_dir: Path | None, key: bytes | None) -> Path | None:
    """The replay-protection state folder of a keyed node (checked writable now, before anything starts)."""
    if key is None:
        return None
    from swarm_follow.freshness import FreshnessError, check_state_dir

    key_path = key_file_path(key_file)
    folder = state_dir if state_dir is not None else Path(f"{key_path}.state")
    try:
        check_state_dir(folder)
    except FreshnessError as exc:
        fail(f"{exc} (--state-dir)")
    return folder


def check_log_dir(log_dir: Path | None) -> None:
    """The log folder must be writable before anything flies."""
    if log_dir is None:
        return
    from swarm_follow.runlog import check_writable_dir

    try:
        check_writable_dir(log_dir)
    except OSError as exc:
        fail(f"--log-dir: {exc}")


def check_connection(connect: str) -> None:
    from swarm_follow.mavlink.connstr import ConnectionStringError, parse_connection

    try:
        parse_connection(connect)
    except ConnectionStringError as exc:
        fail(str(exc))


def check_laws(controller: str, estimator: str, formation: str) -> None:
    from swarm_follow.core import controllers, estimation, formations

    names = controllers.law_names()
    if controller not in names:
        fail(f"unknown controller {controller!r}; choose one of: {', '.join(names)}")
    if estimator not in estimation.estimator_names():
        fail(f"unknown estimator {estimator!r}; choose one of: {', '.join(estimation.estimator_names())}")
    try:
        formations.check_formation_name(formation)
    except formations.FormationError as exc:
        fail(str(exc))
