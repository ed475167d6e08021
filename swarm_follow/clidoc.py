"""The CLI reference (``docs/cli.md``), generated from the CLI's own ``--help`` so it stays true.

``python -m swarm_follow.clidoc > docs/cli.md`` regenerates it; a test fails when it is stale.
"""

from __future__ import annotations

import os

from typer.testing import CliRunner

from swarm_follow.cli import app

COMMANDS: tuple[tuple[str, ...], ...] = (
    (),
    ("run",),
    ("node", "master"),
    ("node", "follower"),
    ("sim",),
    ("sitl",),
    ("bench",),
    ("tune",),
    ("report",),
    ("gcs",),
    ("formations",),
    ("laws",),
)


def command_help(path: tuple[str, ...]) -> str | None:
    """The ``--help`` text of ``swarm-follow PATH`` at a fixed width, or None if no such command."""
    env = {**os.environ, "COLUMNS": "100", "TERM": "dumb", "NO_COLOR": "1"}
    result = CliRunner().invoke(app, [*path, "--help"], env=env, prog_name="swarm-follow")
    if result.exit_code != 0:
        return None
    return "\n".join(line.rstrip() for line in result.output.strip().splitlines())


def render() -> str:
    """The whole reference as Markdown."""
    parts = [
        "# swarm-follow CLI reference",
        "",
        "Generated from the CLI's own help by `python -m swarm_follow.clidoc > docs/cli.md`; "
        "`tests/test_clidoc.py` fails when it is out of date.",
        "",
    ]
    for path in COMMANDS:
        text = command_help(path)
        if text is None:
            continue
        name = " ".join(("swarm-follow", *path))
        parts += [f"## `{name}`", "", "```", text, "```", ""]
    return "\n".join(parts)


if __name__ == "__main__":  # pragma: no cover
    print(render(), end="")
