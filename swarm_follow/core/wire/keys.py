"""The pre-shared key: a fresh random one, or one read from a key file (hex or raw, ≥ 16 bytes)."""

from __future__ import annotations

import os
import secrets
import stat
import string

from swarm_follow.core.wire.codec import MAX_KEY_FILE_BYTES, MIN_KEY_SIZE, KeyFileError


def new_key() -> bytes:
    """A fresh random 32-byte key (write it with ``path.write_text(key.hex())``)."""
    return secrets.token_bytes(32)


def load_key(path: str | os.PathLike[str]) -> bytes:
    """Read a shared key file: hex text (whitespace ignored) or, if not hex, the raw bytes; ≥ 16 bytes.

    Raises :class:`KeyFileError` for a missing/unreadable file, anything but a regular file (a FIFO would
    block, ``/dev/zero`` never end), a file over :data:`MAX_KEY_FILE_BYTES` or a key shorter than 16 bytes.
    """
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
    text = b"".join(raw.split())
    hexdigits = string.hexdigits.encode()
    if text and len(text) % 2 == 0 and all(c in hexdigits for c in text):
        key = bytes.fromhex(text.decode("ascii"))
        kind = "hex"
    else:
        key = raw
        kind = "raw"
    if len(key) < MIN_KEY_SIZE:
        raise KeyFileError(
            f"key file {os.fspath(path)!r} holds a {len(key)}-byte {kind} key; at least {MIN_KEY_SIZE} "
            f"bytes ({2 * MIN_KEY_SIZE} hex digits) are required"
        )
    return key
