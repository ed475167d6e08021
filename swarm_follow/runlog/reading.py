"""Reading a run folder back: :func:`load_run` gives a :class:`Run` (the master's, the followers' and
the truth logs as DataFrames, summary.json)."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pandas is imported where a log is read, not by a node that only writes one
    import pandas as pd

from swarm_follow.runlog.columns import MASTER_LOG, MISSION_PHASE, SUMMARY_JSON, TRUTH_LOG


@dataclass
class Run:
    """A run folder read back: the master's log, each follower's log, and summary.json if present."""

    directory: Path
    master: pd.DataFrame | None
    followers: dict[str, pd.DataFrame] = field(default_factory=dict)
    summary: dict[str, Any] | None = None
    truth: pd.DataFrame | None = None
    """The simulator's truth record (``truth.csv``, :data:`TRUTH_COLUMNS`), when the backend wrote one."""

    def mission_interval_s(self) -> tuple[float, float] | None:
        """``(start_s, end_s)`` of the master's mission phase (first and last row with phase == mission)."""
        if self.master is None or "phase" not in self.master or "t_s" not in self.master:
            return None
        t = self.master["t_s"].to_numpy(dtype=float)[in_mission(self.master["phase"])]
        t = t[np.isfinite(t)]
        if t.size == 0:
            return None
        return float(t.min()), float(t.max())


def in_mission(phase: pd.Series) -> np.ndarray:
    """Boolean mask of rows whose phase is :data:`MISSION_PHASE` (missing phases count as not)."""
    return np.asarray(phase.astype("string").eq(MISSION_PHASE).fillna(False).to_numpy(dtype=bool))


class RunLogError(ValueError):
    """A run folder cannot be read (missing folder, unreadable CSV)."""


def read_log_csv(path: Path) -> pd.DataFrame:
    import pandas as pd

    try:
        return pd.read_csv(path, keep_default_na=True, dtype={"phase": "string", "safety_state": "string"})
    except pd.errors.EmptyDataError:
        raise RunLogError(f"{path}: empty log (no header)") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise RunLogError(f"{path}: cannot parse: {str(exc).splitlines()[0]}") from None


def load_run(run_dir: str | Path) -> Run:
    """Read ``master.csv``, every ``follower_<id>.csv``, ``truth.csv`` and ``summary.json`` (each optional) of a
    run folder."""
    d = Path(run_dir)
    if not d.is_dir():
        raise RunLogError(f"{d}: no such run folder")
    master_path = d / MASTER_LOG
    master = read_log_csv(master_path) if master_path.is_file() else None
    followers: dict[str, pd.DataFrame] = {}
    for f in sorted(d.glob("follower_*.csv"), key=lambda p: _natural_key(p.stem)):
        followers[f.stem.removeprefix("follower_")] = read_log_csv(f)
    truth_path = d / TRUTH_LOG
    truth = read_log_csv(truth_path) if truth_path.is_file() else None
    summary = None
    sp = d / SUMMARY_JSON
    if sp.is_file():
        try:
            summary = json.loads(sp.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise RunLogError(f"{sp}: not valid JSON: {exc}") from None
    return Run(directory=d, master=master, followers=followers, summary=summary, truth=truth)


def _natural_key(s: str) -> list[Any]:
    return [int(x) if x.isdigit() else x for x in re.split(r"(\d+)", s)]
