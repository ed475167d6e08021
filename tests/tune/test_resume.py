"""A study interrupted and resumed asks, flies and tells the same trials as one flown in one go: after a
``trials`` limit, and after an interruption that cut a batch in flight (its trials left running)."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

from swarm_follow import tune
from swarm_follow.tune.study import finished_trials


class Inline:
    """An executor flying in this process, each distinct flight once (``cache``, shared between the
    studies of a test: the flights are pure functions of their settings, so only the study differs).
    ``interrupt_at``: the call (1-based) that raises KeyboardInterrupt instead, as a Ctrl-C would."""

    workers = 1

    def __init__(self, cache: dict[str, Any], interrupt_at: int | None = None) -> None:
        self.cache = cache
        self.interrupt_at = interrupt_at
        self.calls = 0

    def imap_unordered(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        self.calls += 1
        if self.calls == self.interrupt_at:
            raise KeyboardInterrupt
        for i, item in enumerate(items):
            key = repr(item)
            if key not in self.cache:
                self.cache[key] = fn(item)
            yield i, self.cache[key]

    def close(self) -> None:
        pass


FLIGHTS: dict[str, Any] = {}
"""The flights flown by this module's tests (the second test's first steps are the first's flights)."""


def tiny_study(trials: int, **changes: Any) -> tune.TuneConfig:
    """One flight a trial: the first 10 s of zigzag (the shortest excerpt allowed), one period, no loss."""
    settings: dict[str, Any] = {
        "trials": trials,
        "seed": 7,
        "train_missions": ("zigzag",),
        "train_periods_s": (0.5,),
        "train_losses": (0.0,),
        "excerpt_s": 10.0,
        "parallel_trials": 2,
    }
    return tune.TuneConfig(**(settings | changes))


def history(study: Any) -> list[tuple[int, str, dict[str, float], float | None]]:
    """The finished trials, in order: number, state, parameters, value."""
    return [(t.number, t.state.name, t.params, t.value) for t in finished_trials(study)]


def best_of(study: Any) -> tuple[int, dict[str, float], float] | None:
    best = tune.best_trial(study)
    return None if best is None else (best.number, best.params, best.value)


@pytest.mark.slow
@pytest.mark.timeout(600)  # ≤ 6 ten-second excerpts, each flown once: under a minute on a loaded machine
def test_an_interrupted_study_resumes_to_the_same_trials_and_best(tmp_path: Path) -> None:
    pytest.importorskip("optuna")
    cache = FLIGHTS
    full = tiny_study(6)
    full.validate()

    once = tune.open_study(full, tmp_path / "once")
    tune.run_study(full, once, Inline(cache), quiet=True)
    expected = history(once)
    assert len(expected) == 6
    assert expected[0][2] == tune.default_params(full.controller)  # the first trial: the law's defaults
    assert len({repr(params) for _, _, params, _ in expected}) == 6  # no trial asked twice
    assert any(value is not None and math.isfinite(value) for *_, value in expected)
    flown = len(cache)  # the distinct flights (a trial rejected by its margins flies none)

    # Stopped after its first batch by a trials limit, then continued in a new process's way: reopened.
    limited = tmp_path / "limited"
    tune.run_study(tiny_study(2), tune.open_study(tiny_study(2), limited), Inline(cache), quiet=True)
    resumed = tune.open_study(full, limited)
    tune.run_study(full, resumed, Inline(cache), quiet=True)
    assert history(resumed) == expected
    assert best_of(resumed) == best_of(once)

    # Interrupted while its second batch flew: that batch's trials are left running in the storage.
    cut = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        tune.run_study(full, tune.open_study(full, cut), Inline(cache, interrupt_at=2), quiet=True)
    reopened = tune.open_study(full, cut)
    running = [t for t in reopened.trials if t.state.name == "RUNNING"]
    assert len(reopened.trials) == 4 and running and {t.number for t in running} <= {2, 3}
    tune.run_study(full, reopened, Inline(cache), quiet=True)
    assert history(reopened) == expected
    assert best_of(reopened) == best_of(once)
    assert len(reopened.trials) == 6  # the cut trials flown again under their own numbers: none failed
    assert len(cache) == flown  # every study flew the same flights


@pytest.mark.timeout(600)  # 4 more excerpts (the first steps are the test above's flights, when it ran)
def test_a_trial_cut_after_reporting_a_step_is_flown_again_under_its_number(tmp_path: Path) -> None:
    pytest.importorskip("optuna")
    full = tiny_study(4, train_latencies_s=(0.0, 0.1), flights_per_step=1)  # two steps a trial
    full.validate()
    once = tune.open_study(full, tmp_path / "once")
    tune.run_study(full, once, Inline(FLIGHTS), quiet=True)
    expected = history(once)
    assert len(expected) == 4

    # Interrupted in the second batch's second step: its live trials have reported their first.
    cut = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        tune.run_study(full, tune.open_study(full, cut), Inline(FLIGHTS, interrupt_at=4), quiet=True)
    reopened = tune.open_study(full, cut)
    running = [t for t in reopened.trials if t.state.name == "RUNNING"]
    assert running and all(list(t.intermediate_values) == [0] for t in running)
    tune.run_study(full, reopened, Inline(FLIGHTS), quiet=True)
    assert history(reopened) == expected
    assert best_of(reopened) == best_of(once)
    assert [list(t.intermediate_values) for t in finished_trials(reopened)] == [
        list(t.intermediate_values) for t in finished_trials(once)
    ]
