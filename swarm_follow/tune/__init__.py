"""``swarm-follow tune``: a law's gains chosen by Optuna on training flights, checked on held-out ones.

How the search, the parallel and deterministic batches and the held-out check work: docs/design/tune.md.
Optuna and Ray are optional (``pip install -e '.[tune]'``): Optuna is imported only when a study runs, Ray
only through the ray executor.
"""

from swarm_follow.tune.config import (
    BEST_JSON,
    DEFAULT_EXCERPT_S,
    DEFAULT_HELDOUT_LOSSES,
    DEFAULT_HELDOUT_MISSIONS,
    DEFAULT_HELDOUT_PERIODS_S,
    DEFAULT_TRAIN_LOSSES,
    DEFAULT_TRAIN_MISSIONS,
    DEFAULT_TRAIN_PERIODS_S,
    EXCERPT_RAMP_S,
    FIGURES,
    REPORT_MD,
    TRAIN_SPACING_M,
    TRIALS_CSV,
    Objective,
    TuneConfig,
    TuneError,
)
from swarm_follow.tune.evaluation import evaluate, run_tune
from swarm_follow.tune.flights import TuneFlight, fly_tune_flight, mission_excerpt, set_figures, set_flights
from swarm_follow.tune.margins import default_params, law_margins
from swarm_follow.tune.report import report_markdown, trials_table
from swarm_follow.tune.study import best_trial, open_study, run_study
from swarm_follow.tune.throughput import measure_executors

__all__ = [
    "BEST_JSON",
    "DEFAULT_EXCERPT_S",
    "DEFAULT_HELDOUT_LOSSES",
    "DEFAULT_HELDOUT_MISSIONS",
    "DEFAULT_HELDOUT_PERIODS_S",
    "DEFAULT_TRAIN_LOSSES",
    "DEFAULT_TRAIN_MISSIONS",
    "DEFAULT_TRAIN_PERIODS_S",
    "EXCERPT_RAMP_S",
    "FIGURES",
    "REPORT_MD",
    "TRAIN_SPACING_M",
    "TRIALS_CSV",
    "Objective",
    "TuneConfig",
    "TuneError",
    "TuneFlight",
    "best_trial",
    "default_params",
    "evaluate",
    "fly_tune_flight",
    "law_margins",
    "measure_executors",
    "mission_excerpt",
    "open_study",
    "report_markdown",
    "run_study",
    "run_tune",
    "set_figures",
    "set_flights",
    "trials_table",
]
