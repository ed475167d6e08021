"""``swarm-follow report RUN_DIR``: plots, a one-page report and a KML file from a run folder.

What it draws, the frames and the ideal slot: docs/design/report.md.
"""

from swarm_follow.report.data import (
    FollowerTrack,
    ReportError,
    RunData,
    finite_or_none,
    prepare_run,
)
from swarm_follow.report.figures import (
    DPI,
    MASTER_COLOR,
    PLOT_NAMES,
    PLOTTERS,
    plot_altitude,
    plot_compare,
    plot_packets,
    plot_plan_view,
    plot_slot_error,
    plot_velocity,
)
from swarm_follow.report.kml import run_kml, write_run_kml
from swarm_follow.report.page import CompareFiles, ReportFiles, compare_runs, make_report, report_command
from swarm_follow.report.tables import (
    html_table,
    markdown_table,
    summary_rows,
    turn_table,
)

__all__ = [
    "DPI",
    "MASTER_COLOR",
    "PLOTTERS",
    "PLOT_NAMES",
    "CompareFiles",
    "FollowerTrack",
    "ReportError",
    "ReportFiles",
    "RunData",
    "compare_runs",
    "finite_or_none",
    "html_table",
    "make_report",
    "markdown_table",
    "plot_altitude",
    "plot_compare",
    "plot_packets",
    "plot_plan_view",
    "plot_slot_error",
    "plot_velocity",
    "prepare_run",
    "report_command",
    "run_kml",
    "summary_rows",
    "turn_table",
    "write_run_kml",
]
