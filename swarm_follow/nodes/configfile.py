"""A node's configuration as a JSON file: what ``swarm-follow run`` writes into the run folder for each node
process it starts (``node_master.json``, ``node_follower_<sysid>.json``) and what ``swarm-follow node
master|follower --config FILE`` reads back. One codec for every config dataclass (:class:`FollowerConfig`,
:class:`MasterConfig` and those nested in them, :class:`SafetyConfig` among them): fields by name, nested
dataclasses as objects, non-finite numbers as the strings ``"inf"``, ``"-inf"``, ``"nan"``."""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

CONFIG_FORMAT = 1
"""Version of the file layout: ``{"format": 1, "role": ..., "config": {...}}`` (and ``"mission"``)."""


class ConfigFileError(ValueError):
    """A config file that cannot be read back (one line: the file and what is wrong)."""


def to_data(obj: Any, *, exclude: tuple[str, ...] = ()) -> Any:
    """``obj`` as JSON-ready data: a dataclass as a dict of its fields (those in ``exclude`` left out, at the
    top level only), tuples as lists, paths as strings, non-finite floats as strings."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {
            f.name: to_data(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.name not in exclude
        }
    if isinstance(obj, dict):
        return {str(k): to_data(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_data(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    return obj


def from_data(cls: type[T], data: Any, **extra: Any) -> T:
    """Rebuild a ``cls`` dataclass from :func:`to_data`'s output (``extra``: fields given directly, those
    left out with ``exclude``). ValueError for unknown fields or a value of the wrong kind."""
    if not isinstance(data, dict):
        raise ValueError(f"{cls.__name__}: expected an object, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{cls.__name__} has no field {unknown[0]!r}")
    values = {name: _value(hints[name], value, f"{cls.__name__}.{name}") for name, value in data.items()}
    try:
        return cls(**values, **extra)
    except TypeError as exc:
        raise ValueError(f"{cls.__name__}: {exc}") from None


def _value(hint: Any, value: Any, where: str) -> Any:
    """``value`` as the type ``hint`` names: nested dataclasses rebuilt, lists back to tuples, numbers."""
    options = typing.get_args(hint) if _is_union(hint) else (hint,)
    if value is None:
        if type(None) in options or hint is Any:
            return None
        raise ValueError(f"{where} cannot be null")
    for option in options:
        if dataclasses.is_dataclass(option) and isinstance(option, type) and isinstance(value, dict):
            return from_data(option, value)
    for option in options:
        origin = typing.get_origin(option) or option
        if origin is tuple and isinstance(value, list):
            return tuple(value)
        if option is float and isinstance(value, str | int | float) and not isinstance(value, bool):
            try:
                return float(value)
            except ValueError:
                raise ValueError(f"{where} must be a number, got {value!r}") from None
        if option is Path and isinstance(value, str):
            return Path(value)
    return value


def _is_union(hint: Any) -> bool:
    return typing.get_origin(hint) in (typing.Union, types.UnionType)


def write_config_file(path: Path, role: str, config: Any, **fields: Any) -> Path:
    """Write ``config`` (a node's config dataclass) to ``path``; ``fields``: more top-level entries (the
    master's ``mission``, which the config holds as a loaded flight; such config fields are left out)."""
    document = {
        "format": CONFIG_FORMAT,
        "role": role,
        **fields,
        "config": to_data(config, exclude=tuple(fields)),
    }
    path.write_text(json.dumps(document, indent=2) + "\n")
    return path


def read_config_file(path: Path, role: str) -> dict[str, Any]:
    """The document at ``path`` (as :func:`write_config_file` wrote it for ``role``); ConfigFileError."""
    try:
        document = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ConfigFileError(f"--config {path}: {exc}") from None
    if not isinstance(document, dict) or not isinstance(document.get("config"), dict):
        raise ConfigFileError(f'--config {path}: not a node config file (no "config" object)')
    if document.get("format") != CONFIG_FORMAT:
        raise ConfigFileError(f"--config {path}: format {document.get('format')!r}, expected {CONFIG_FORMAT}")
    if document.get("role") != role:
        raise ConfigFileError(f"--config {path}: a {document.get('role')!r} config, not a {role!r} one")
    return document


def load_config(cls: type[T], path: Path, role: str, **extra: Any) -> T:
    """The ``cls`` config in the file at ``path`` (``extra``: the fields the file holds elsewhere)."""
    document = read_config_file(path, role)
    try:
        return from_data(cls, document["config"], **extra)
    except ValueError as exc:
        raise ConfigFileError(f"--config {path}: {exc}") from None


__all__ = [
    "CONFIG_FORMAT",
    "ConfigFileError",
    "from_data",
    "load_config",
    "read_config_file",
    "to_data",
    "write_config_file",
]
