"""The pre-shared key: a fresh random one, or the key a key file's bytes hold (hex or raw, ≥ 16 bytes).

Pure: reading the file is the shell's (:func:`swarm_follow.cli.checks.read_key_file`)."""

from __future__ import annotations

import secrets
import string

from swarm_follow.core.wire.codec import MIN_KEY_SIZE, KeyFileError


def new_key() -> bytes:
    """A fresh random 32-byte key (write it with ``path.write_text(key.hex())``)."""
    return secrets.token_bytes(32)


def key_from_bytes(raw: bytes, source: str = "key file") -> bytes:
    """The key ``raw`` (a key file's contents) holds: hex text (whitespace ignored) or, if not hex, the raw
    bytes. Raises :class:`KeyFileError` for a key shorter than :data:`MIN_KEY_SIZE` bytes, the message
    naming ``source`` (e.g. ``key file '/etc/swarm.key'``)."""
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
            f"{source} holds a {len(key)}-byte {kind} key; at least {MIN_KEY_SIZE} "
            f"bytes ({2 * MIN_KEY_SIZE} hex digits) are required"
        )
    return key
