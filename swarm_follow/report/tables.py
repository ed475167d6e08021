"""The report's tables: the summary per follower, the formation's turns and the run's settings, as
Markdown or HTML."""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from typing import Any

_TABLE = (
    ("rms_error_m", "RMS error m", "{:.2f}"),
    ("p95_error_m", "p95 m", "{:.2f}"),
    ("max_error_m", "max m", "{:.2f}"),
    ("rms_error_h_m", "RMS horiz. m", "{:.2f}"),
    ("rms_error_frame_m", "RMS vs frame m", "{:.2f}"),
    ("max_error_frame_m", "max vs frame m", "{:.2f}"),
    ("belief_rms_error_m", "belief RMS m", "{:.2f}"),
    ("min_separation_m", "min sep. m", "{:.1f}"),
    ("min_separation_with", "closest to", "{}"),
    ("packets_received", "packets rx", "{}"),
    ("packets_rejected", "rejected", "{}"),
    ("p99_master_age_s", "p99 age s", "{:.2f}"),
)


def format_cell(value: Any, fmt: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    try:
        return fmt.format(value)
    except (ValueError, TypeError):
        return str(value)


def summary_rows(summary: Mapping[str, Mapping[str, Any]]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the summary table (one row per follower; ``–`` for missing values)."""
    header = ["follower", *(title for _, title, _ in _TABLE)]
    rows = [[_follower_label(name, s), *(format_cell(s.get(key), fmt) for key, _, fmt in _TABLE)]
            for name, s in summary.items()]  # fmt: skip
    return header, rows


def turn_table(summary_json: Any) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the formation's turns (``summary.json``'s ``turns``; none when absent)."""
    turns = summary_json.get("turns") if isinstance(summary_json, dict) else None
    header = ["began s into the mission", "turning s", "re-formed after s", "min separation m"]
    if not isinstance(turns, list):
        return header, []
    rows = [
        [format_cell(t.get("start_s"), "{:.1f}"), format_cell(t.get("turn_s"), "{:.1f}"), format_cell(t.get("reform_s"), "{:.1f}"),
         format_cell(t.get("min_separation_m"), "{:.1f}")]
        for t in turns
        if isinstance(t, dict)
    ]  # fmt: skip
    return header, rows


def _follower_label(name: str, s: Mapping[str, Any]) -> str:
    """The follower's name; a node that died says so (its metrics stop there while its copter flew on; its
    separation goes on from the simulator's truth when the run has one)."""
    died = s.get("node_died")
    if not isinstance(died, Mapping):
        return str(name)
    truth = (
        "; min sep from simulator truth to the end" if s.get("separation_truth_from_t_s") is not None else ""
    )
    return f"{name} (NODE DIED: exit {died.get('exit_code')}, {format_cell(died.get('after_s'), '{:.0f}')} s in{truth})"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def html_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


_SETTING_KEYS = ("formation", "followers", "spacing_m", "mission", "controller", "estimator", "period_s",
                 "backend", "latency_s", "loss")  # fmt: skip


def settings_table(settings: Mapping[str, Any]) -> list[list[str]]:
    return [[k, str(settings[k])] for k in _SETTING_KEYS if k in settings]
