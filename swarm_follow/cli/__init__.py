"""The ``swarm-follow`` command: thin, over functions that can be called from Python.

One module per command group (:mod:`.run`, :mod:`.node`, :mod:`.sim` with ``sitl``, :mod:`.studies` with
``bench`` and ``tune``, :mod:`.tools` with ``report``, ``gcs``, ``formations`` and ``laws``); the options they
share are declared once in :mod:`.options` (each option's type and help, the groups of options several
commands take, and :func:`~.options.config_from`, which copies options into a config by name), the input
checks in :mod:`.checks`. Every bad input (an option out
of range, a missing mission file, a bad connection string or key file) ends in one line
``swarm-follow: error: ...`` on stderr and exit code 2, with nothing started.
"""

from __future__ import annotations

import sys

import typer

from swarm_follow.cli import node, run, sim, studies, tools  # noqa: F401  (each registers its commands)
from swarm_follow.cli.app import app, node_app
from swarm_follow.cli.checks import EXIT_USAGE, CliError, fail, load_law_params, parse_params

try:  # typer ≥ 0.16 vendors click
    from typer._click.exceptions import ClickException
except ImportError:  # pragma: no cover - older typer
    from click.exceptions import ClickException  # type: ignore[no-redef,assignment,unused-ignore]

_params = parse_params
"""``NAME=VALUE`` options as a dict of numbers (:func:`swarm_follow.cli.checks.parse_params`)."""
_law_params = load_law_params
"""``--controller-params FILE`` then ``--controller-param`` (:func:`swarm_follow.cli.checks.load_law_params`)."""


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point: bad input → one error line and exit code 2."""
    try:
        result = app(args=argv, standalone_mode=False)
    except CliError as exc:
        print(f"swarm-follow: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except ClickException as exc:
        print(f"swarm-follow: error: {exc.format_message()}", file=sys.stderr)
        return EXIT_USAGE
    except typer.Exit as exc:
        return int(exc.exit_code)
    except typer.Abort:
        print("swarm-follow: aborted", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("swarm-follow: interrupted", file=sys.stderr)
        return 130
    return int(result) if isinstance(result, int) else 0


__all__ = ["EXIT_USAGE", "CliError", "app", "fail", "main", "node_app"]
