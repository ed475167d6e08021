"""``swarm-follow report RUN_DIR``: plots, a one-page report and a KML file from a run folder.

What it draws, the frames and the ideal slot: docs/design/report.md.
"""

from swarm_follow.report.data import (
    FollowerTrack,
    ReportError,
    RunData,
    as_run_data,
    finite_or_none,
    float_col,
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
    unique_labels,
)
from swarm_follow.report.kml import (
    ALTITUDE_MODES,
    KML_NS,
    KmlError,
    Track,
    build_kml,
    palette_color,
    run_kml,
    write_kml,
    write_run_kml,
)
from swarm_follow.report.page import CompareFiles, ReportFiles, compare_runs, make_report, report_command
from swarm_follow.report.tables import (
    format_cell,
    html_table,
    markdown_table,
    settings_table,
    summary_rows,
    turn_table,
)

__all__ = [
    "ALTITUDE_MODES",
    "DPI",
    "KML_NS",
    "MASTER_COLOR",
    "PLOTTERS",
    "PLOT_NAMES",
    "CompareFiles",
    "FollowerTrack",
    "KmlError",
    "ReportError",
    "ReportFiles",
    "RunData",
    "Track",
    "as_run_data",
    "build_kml",
    "compare_runs",
    "finite_or_none",
    "float_col",
    "format_cell",
    "html_table",
    "make_report",
    "markdown_table",
    "palette_color",
    "plot_altitude",
    "plot_compare",
    "plot_packets",
    "plot_plan_view",
    "plot_slot_error",
    "plot_velocity",
    "prepare_run",
    "report_command",
    "run_kml",
    "settings_table",
    "summary_rows",
    "turn_table",
    "unique_labels",
    "write_kml",
    "write_run_kml",
]
