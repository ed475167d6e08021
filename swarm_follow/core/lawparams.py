"""Follower-law parameter files: ``--controller-params FILE`` of ``run`` and ``node follower``.

A JSON object, either the ``best.json`` that ``swarm-follow tune`` writes (its ``params`` object, and its
``controller``, which must then be the law flown) or a plain ``{"name": number, ...}``. Every name must be
one of the law's parameters (``swarm-follow laws``). Problems are one-line :class:`LawParamsError`\\ s.
The core only parses the text; the shell reads the file (:func:`swarm_follow.cli.checks.read_params_file`).
"""

from __future__ import annotations

import json
import math
from typing import Any

from swarm_follow.core import controllers

__all__ = ["LawParamsError", "parse_controller_params"]


class LawParamsError(ValueError):
    """A bad parameters file, one line naming the file."""


def parse_controller_params(text: str, controller: str, source: str) -> dict[str, float]:
    """The law parameters in ``text`` (the file ``source`` holds) for ``controller`` (name → number)."""
    try:
        data: Any = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LawParamsError(f"{source}:{exc.lineno}: not JSON: {exc.msg}") from None
    if not isinstance(data, dict):
        raise LawParamsError(f"{source}: expected a JSON object of law parameters")
    if "params" in data:
        named = data.get("controller")
        if named is not None and named != controller:
            raise LawParamsError(
                f"{source}: parameters of controller {named!r}, but the law flown is {controller!r}"
            )
        data = data["params"]
        if not isinstance(data, dict):
            raise LawParamsError(f"{source}: 'params' must be an object of name → number")
    try:
        accepted = controllers.controller_params(controller)
    except ValueError as exc:
        raise LawParamsError(str(exc)) from None
    out: dict[str, float] = {}
    for name, value in data.items():
        if name not in accepted:
            raise LawParamsError(
                f"{source}: controller {controller!r} has no parameter {name!r} (accepted: {', '.join(accepted)})"
            )
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise LawParamsError(f"{source}: {name} must be a finite number, got {value!r}")
        out[name] = float(value)
    return out
