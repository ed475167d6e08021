"""The run folder and its CSV logs: what a flight leaves behind, and how to read it back.

The folder's layout, the logs' conventions and the metrics: docs/design/runlog.md. Writing a log needs no
pandas (a flying node writes them): pandas is imported where a log is read.
"""

from swarm_follow.runlog.columns import (
    FOLLOWER_COLUMNS,
    MASTER_COLUMNS,
    MASTER_LOG,
    MISSION_PHASE,
    SUMMARY_JSON,
    THESIS_COLUMNS,
    TRUTH_COLUMNS,
    TRUTH_GAP_S,
    TRUTH_LOG,
    Column,
    column_names,
    columns_markdown,
    follower_log_name,
)
from swarm_follow.runlog.outputs import (
    parquet_available,
    thesis_table,
    write_parquet_copies,
    write_run_outputs,
    write_thesis_csv,
)
from swarm_follow.runlog.reading import Run, RunLogError, in_mission, load_run, read_log_csv
from swarm_follow.runlog.summary import (
    continue_from_truth,
    float_column,
    ned_m,
    summarize_run,
    summarize_turns,
    truth_tracks,
)
from swarm_follow.runlog.writing import CsvLog, RunFolder, check_writable_dir, format_value

__all__ = [
    "FOLLOWER_COLUMNS",
    "MASTER_COLUMNS",
    "MASTER_LOG",
    "MISSION_PHASE",
    "SUMMARY_JSON",
    "THESIS_COLUMNS",
    "TRUTH_COLUMNS",
    "TRUTH_GAP_S",
    "TRUTH_LOG",
    "Column",
    "CsvLog",
    "Run",
    "RunFolder",
    "RunLogError",
    "check_writable_dir",
    "column_names",
    "columns_markdown",
    "continue_from_truth",
    "float_column",
    "follower_log_name",
    "format_value",
    "in_mission",
    "load_run",
    "ned_m",
    "parquet_available",
    "read_log_csv",
    "summarize_run",
    "summarize_turns",
    "thesis_table",
    "truth_tracks",
    "write_parquet_copies",
    "write_run_outputs",
    "write_thesis_csv",
]
