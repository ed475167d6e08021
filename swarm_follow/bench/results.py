"""The benchmark's result files: flights.csv, followers.csv, errors.csv written and read back, and
bench.md (the Markdown tables of the flights, the checks and the missions)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from swarm_follow.bench.checks import Check, mission_report, speed_summary
from swarm_follow.bench.flight import FlightOutcome
from swarm_follow.bench.matrix import DEFAULT_LAW, MISSION_FOLLOWERS, BenchError

__all__ = [
    "ERRORS_CSV",
    "FLIGHTS_CSV",
    "REPORT_MD",
    "load_outcomes",
    "load_rows",
    "markdown_report",
    "write_results",
]

FLIGHTS_CSV = "flights.csv"
FOLLOWERS_CSV = "followers.csv"
ERRORS_CSV = "errors.csv"
REPORT_MD = "bench.md"
CHECKS_JSON = "checks.json"

MARKDOWN_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("controller", "law", "s"),
    ("params", "params", "s"),
    ("estimator", "estimator", "s"),
    ("mission", "mission", "s"),
    ("followers", "N", "d"),
    ("period_s", "period s", "g"),
    ("loss", "loss", "g"),
    ("latency_s", "latency s", "g"),
    ("jitter_s", "jitter s", "g"),
    ("rms_error_m", "RMS m", ".2f"),
    ("p95_error_m", "p95 m", ".2f"),
    ("max_error_m", "max m", ".2f"),
    ("overshoot_m", "overshoot m", ".2f"),
    ("time_to_settle_s", "settle s", ".1f"),
    ("min_separation_m", "min sep m", ".1f"),
    ("commands_sent", "commands", ".0f"),
    ("speed_factor", "speed ×", ".0f"),
    ("status", "status", "s"),
)


def _cell(value: Any, fmt: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if fmt == "s":
        return str(value)
    if fmt == "d":
        return str(int(value))
    return format(float(value), fmt)


def markdown_table(rows: pd.DataFrame, columns: Sequence[tuple[str, str, str]] = MARKDOWN_COLUMNS) -> str:
    """A Markdown table of result rows (NaN as –)."""
    cols = [c for c in columns if c[0] in rows.columns]
    lines = ["| " + " | ".join(c[1] for c in cols) + " |", "|" + "---|" * len(cols)]
    for _, r in rows.iterrows():
        lines.append("| " + " | ".join(_cell(r[c[0]], c[2]) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def write_results(
    outcomes: Sequence[FlightOutcome], out_dir: Path, *, series_ids: Iterable[str] | None = None
) -> pd.DataFrame:
    """Write flights.csv, followers.csv and (for ``series_ids``, default all) errors.csv; return the rows."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = pd.DataFrame([o.row for o in outcomes])
    rows.to_csv(out_dir / FLIGHTS_CSV, index=False)
    frows = pd.DataFrame([fr for o in outcomes for fr in o.follower_rows])
    frows.to_csv(out_dir / FOLLOWERS_CSV, index=False)
    wanted = None if series_ids is None else set(series_ids)
    parts = []
    for o in outcomes:
        fid = o.row["flight_id"]
        if wanted is not None and fid not in wanted:
            continue
        for name, (t, e) in o.series.items():
            parts.append(pd.DataFrame({"flight_id": fid, "follower": name, "t_s": t, "error_m": e}))
    errors = pd.concat(parts) if parts else pd.DataFrame(columns=["flight_id", "follower", "t_s", "error_m"])
    errors.to_csv(out_dir / ERRORS_CSV, index=False, float_format="%.3f")
    return rows


def load_rows(out_dir: Path) -> pd.DataFrame:
    """flights.csv of an earlier bench (the evaluators take these rows)."""
    path = Path(out_dir) / FLIGHTS_CSV
    if not path.is_file():
        raise BenchError(f"{path}: no such results file")
    rows = pd.read_csv(path, keep_default_na=True, dtype={"params": str, "message": str, "status": str})
    for col in ("params", "message"):
        if col in rows:
            rows[col] = rows[col].fillna("")
    return rows


def load_outcomes(out_dir: Path) -> list[FlightOutcome]:
    """The outcomes of an earlier bench in ``out_dir`` (rows, follower rows, error series), for resuming."""
    out_dir = Path(out_dir)
    rows = load_rows(out_dir)
    fpath, epath = out_dir / FOLLOWERS_CSV, out_dir / ERRORS_CSV
    frows = (
        pd.read_csv(fpath, dtype={"follower": str}) if fpath.is_file() and fpath.stat().st_size > 1 else None
    )
    errors = pd.read_csv(epath, dtype={"follower": str}) if epath.is_file() else None
    outcomes = []
    for _, r in rows.iterrows():
        fid = r["flight_id"]
        follower_rows = (
            frows[frows["flight_id"] == fid].to_dict("records") if frows is not None and len(frows) else []
        )
        series = {}
        if errors is not None and len(errors):
            for name, g in errors[errors["flight_id"] == fid].groupby("follower"):
                series[str(name)] = (g["t_s"].to_numpy(float), g["error_m"].to_numpy(float))
        outcomes.append(FlightOutcome(row=r.to_dict(), follower_rows=follower_rows, series=series))
    return outcomes


def markdown_report(
    rows: pd.DataFrame, checks_repro: Sequence[Check], checks_targets: Sequence[Check]
) -> str:
    """bench.md: the flight table, the reproduction check, the targets, the missions, the speed."""

    def check_table(checks: Sequence[Check]) -> str:
        lines = ["| result | check | numbers |", "|---|---|---|"]
        lines += [f"| {c.status} | {c.claim} | {c.detail} |" for c in checks]
        return "\n".join(lines) + "\n"

    from datetime import UTC, datetime

    counts = rows["status"].astype(str).value_counts().to_dict() if "status" in rows else {}
    status_text = ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
    skipped = rows[rows["status"].astype(str).eq("skipped")] if "status" in rows else rows.iloc[0:0]
    parts = [
        "# swarm-follow bench\n",
        f"Generated {datetime.now(UTC):%Y-%m-%d %H:%M} UTC by `swarm_follow.bench` (the matrix is described in "
        f"docs/design/bench.md). {len(rows)} flights ({status_text}); virtual-time speed: {speed_summary(rows)}.\n",
        "Metrics: slot error against the master's true pose and heading over the master's mission phase; a "
        "flight's row is its worst follower. Formation linear, 50 m spacing, seed 0.\n",
        "## Reproduction of the thesis (upv_followme, period 1.0 s, estimator none)\n",
        check_table(checks_repro),
        "## Targets (issue 5)\n",
        check_table(checks_targets),
    ]
    mr = mission_report(rows)
    if not mr.empty:
        parts += [
            f"## Missions ({DEFAULT_LAW}, {MISSION_FOLLOWERS} followers, period 0.1 s)\n",
            markdown_table(
                mr,
                (
                    ("mission", "mission", "s"),
                    ("frame", "formation frame", "s"),
                    ("p95_error_m", "p95 m", ".2f"),
                    ("rms_error_m", "RMS m", ".2f"),
                    ("rms_error_frame_m", "RMS vs frame m", ".2f"),
                    ("max_error_m", "max m", ".2f"),
                    ("slot_speed_max_m_s", "slot speed max m/s", ".1f"),
                    ("slot_accel_max_m_s2", "slot accel max m/s²", ".1f"),
                    ("limit_reason", "limited by physics?", "s"),
                ),
            ),
        ]
    if len(skipped):
        reasons = sorted({str(m) for m in skipped["message"]})
        parts.append(f"{len(skipped)} flights skipped: " + "; ".join(reasons) + "\n")
    parts += ["## All flights\n", markdown_table(rows)]
    return "\n".join(parts)
