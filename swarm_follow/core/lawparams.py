"""Follower-law parameter files: ``--controller-params FILE`` of ``run`` and ``node follower``.

A JSON object, either the ``best.json`` that ``swarm-follow tune`` writes (its ``params`` object, and its
``controller``, which must then be the law flown) or a plain ``{"name": number, ...}``. Every name must be
one of the law's parameters (``swarm-follow laws``). Problems are one-line :class:`LawParamsError`\\ s.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from swarm_follow.core import controllers

__all__ = ["MAX_PARAMS_BYTES", "LawParamsError", "load_controller_params"]

MAX_PARAMS_BYTES = 1_000_000
"""A parameters file larger than this is refused before it is read."""


class LawParamsError(ValueError):
    """A bad parameters file, one line naming the file."""


def load_controller_params(path: str | Path, controller: str) -> dict[str, float]:
    """The law parameters in ``path`` for ``controller`` (name → number)."""
    p = Path(path)
    try:
        if p.stat().st_size > MAX_PARAMS_BYTES:
            raise LawParamsError(f"{p}: larger than {MAX_PARAMS_BYTES} bytes, not a parameters file")
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise LawParamsError(f"{p}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise LawParamsError(f"{p}: not a UTF-8 text file") from None
    try:
        data: Any = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LawParamsError(f"{p}:{exc.lineno}: not JSON: {exc.msg}") from None
    if not isinstance(data, dict):
        raise LawParamsError(f"{p}: expected a JSON object of law parameters")
    if "params" in data:
        named = data.get("controller")
        if named is not None and named != controller:
            raise LawParamsError(
                f"{p}: parameters of controller {named!r}, but the law flown is {controller!r}"
            )
        data = data["params"]
        if not isinstance(data, dict):
            raise LawParamsError(f"{p}: 'params' must be an object of name → number")
    try:
        accepted = controllers.controller_params(controller)
    except ValueError as exc:
        raise LawParamsError(str(exc)) from None
    out: dict[str, float] = {}
    for name, value in data.items():
        if name not in accepted:
            raise LawParamsError(
                f"{p}: controller {controller!r} has no parameter {name!r} (accepted: {', '.join(accepted)})"
            )
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise LawParamsError(f"{p}: {name} must be a finite number, got {value!r}")
        out[name] = float(value)
    return out
