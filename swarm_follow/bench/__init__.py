"""``swarm-follow bench``: the controller benchmark, the thesis reproduction check and the targets table.

The matrix, the metrics, the outputs and the scale runs are described in docs/design/bench.md. The
modules: :mod:`.matrix` (the flights), :mod:`.flight` (one flight, flown and analysed), :mod:`.results`
(the result files and bench.md), :mod:`.checks` (claims and targets as checks), :mod:`.plots` (the
figures), :mod:`.run` (the driver, :func:`run_bench`), :mod:`.scale` (the real-time scale runs) and
:mod:`.cli` (the one command line, also behind ``swarm-follow bench``).
"""

# Each module's __all__: the names listed once, there (the command line's helpers named here).
from swarm_follow.bench import checks as _checks
from swarm_follow.bench import flight as _flight
from swarm_follow.bench import matrix as _matrix
from swarm_follow.bench import plots as _plots
from swarm_follow.bench import results as _results
from swarm_follow.bench import run as _run
from swarm_follow.bench import scale as _scale
from swarm_follow.bench.checks import *  # noqa: F403
from swarm_follow.bench.cli import _floats, _names, _percentages, main, parse_args
from swarm_follow.bench.flight import *  # noqa: F403
from swarm_follow.bench.matrix import *  # noqa: F403
from swarm_follow.bench.plots import *  # noqa: F403
from swarm_follow.bench.results import *  # noqa: F403
from swarm_follow.bench.run import *  # noqa: F403
from swarm_follow.bench.scale import *  # noqa: F403

__all__ = [
    *_checks.__all__,
    "_floats",
    "_names",
    "_percentages",
    "main",
    "parse_args",
    *_flight.__all__,
    *_matrix.__all__,
    *_plots.__all__,
    *_results.__all__,
    *_run.__all__,
    *_scale.__all__,
]
