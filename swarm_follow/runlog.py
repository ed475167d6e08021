"""The run folder and its CSV logs: what a flight leaves behind, and how to read it back.

Layout of a run folder (``runs/<UTC timestamp>_<name>/`` or a directory the user gives)::

    master.csv              the master's own truth log (MASTER_COLUMNS), a row per new position fix
    follower_<id>.csv       one per follower (FOLLOWER_COLUMNS), a row per control tick
    thesis_<id>.csv         the thesis' semicolon-separated export per follower (write_thesis_csv)
    truth.csv               the simulator's truth of every vehicle (TRUTH_COLUMNS), 10 Hz simulated, embedded backend
    summary.json            per-follower metrics (summarize_run) and the run's settings
    *.parquet               Parquet copies of the CSV logs, when pyarrow or fastparquet is installed
    *.log, *.tlog           process logs and telemetry logs (written by other modules)

Column names and units are defined once, here (:data:`FOLLOWER_COLUMNS`, :data:`MASTER_COLUMNS`);
:func:`columns_markdown` renders them for the docs. Conventions of every log:

* ``t_s`` is the host's event-loop clock (``loop.time()``: monotonic, shared by every process on one host,
  virtual in virtual-time runs), so master and follower rows can be compared sample by sample.
* ``north_m, east_m, down_m`` are NED metres about the run's common reference point (the same for every
  vehicle of a run), ``alt_rel_m`` is metres above home, angles are radians except ``*_deg`` columns.
* Numbers are written compactly (``%.10g``: ~1 mm at 1e-8 degrees of latitude); NaN, None and values that
  cannot be formatted become empty cells, which pandas reads back as NaN. A bad value never raises into
  the caller (a flying node): unknown column names are ignored with one warning per name.

:func:`summarize_run` takes the following phase from the master log (rows with ``phase == "mission"``),
interpolates the master's truth at each follower row (:mod:`swarm_follow.core.metrics`) and reports per
follower ``rms_error_m`` (3-D), ``rms_error_h_m`` (horizontal), p95 and max of both, the belief-based error
of the thesis, and ``min_separation_m`` to any other vehicle during that phase. A follower whose log stops
more than :data:`TRUTH_GAP_S` before the phase ends (its node died) keeps a track in the separation: the
run's truth record (``truth.csv``, written by the simulator, independent of the nodes) continues it.
:func:`write_run_outputs` is the end-of-run step: ``summary.json``, the thesis CSVs, the Parquet copies.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import numbers
import os
import re
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

if TYPE_CHECKING:  # pandas is imported where a log is read, not by a node that only writes one
    import pandas as pd

from swarm_follow.core import metrics

log = logging.getLogger(__name__)

MISSION_PHASE = "mission"
"""The master's phase while it flies the mission: the metrics' following phase."""

MASTER_LOG = "master.csv"
TRUTH_LOG = "truth.csv"
TRUTH_GAP_S = 1.0
"""A follower log ending this long before the mission phase does is continued from the truth record."""
SUMMARY_JSON = "summary.json"
THESIS_COLUMNS: tuple[str, ...] = (
    "Tiempo",
    "Distancia",
    "Error",
    "Master_track",
    "Master_heading",
    "Esclavo_track",
    "Esclavo_heading",
    "Master_lat",
    "Master_lon",
    "Esclavo_lat",
    "Esclavo_lon",
)
"""The thesis' CSV header (ArduSim FollowMe, UPV 2021)."""


def follower_log_name(follower: str | int) -> str:
    """``follower_<id>.csv``."""
    return f"follower_{follower}.csv"


# --------------------------------------------------------------------------------------------- columns


@dataclass(frozen=True)
class Column:
    """A log column: name (with its unit suffix), unit and a one-line description."""

    name: str
    unit: str
    description: str

    def __str__(self) -> str:
        return self.name


_C = Column

_OWN_STATE: tuple[Column, ...] = (
    _C("lat_deg", "deg", "latitude (WGS84) of the latest position fix"),
    _C("lon_deg", "deg", "longitude (WGS84) of the latest position fix"),
    _C("alt_rel_m", "m", "altitude above home"),
    _C("north_m", "m", "position north of the run's reference point"),
    _C("east_m", "m", "position east of the run's reference point"),
    _C("down_m", "m", "position below the run's reference point"),
    _C("vel_n_m_s", "m/s", "velocity north"),
    _C("vel_e_m_s", "m/s", "velocity east"),
    _C("vel_d_m_s", "m/s", "velocity down"),
)

MASTER_COLUMNS: tuple[Column, ...] = (
    _C("t_s", "s", "host event-loop time when the fix was received (shared by all processes of a host)"),
    _C("time_boot_ms", "ms", "the master vehicle's time since boot of the fix (GLOBAL_POSITION_INT)"),
    _C("phase", "", "master node phase: start, takeoff, formation, mission, hover, landing, landed, passive"),
    *_OWN_STATE,
    _C("heading_rad", "rad", "compass heading (0 = north, π/2 = east), wrapped to [-π, π)"),
    _C(
        "heading_rate_rad_s",
        "rad/s",
        "heading rate ψ̇ (clockwise seen from above; the Euler rate, not ATTITUDE's body rate yawspeed)",
    ),
    _C("acc_n_m_s2", "m/s²", "acceleration north (differentiated velocity)"),
    _C("acc_e_m_s2", "m/s²", "acceleration east"),
    _C("acc_d_m_s2", "m/s²", "acceleration down"),
    _C("cmd_vel_n_m_s", "m/s", "scripted pilot's velocity command north (empty when passive)"),
    _C("cmd_vel_e_m_s", "m/s", "scripted pilot's velocity command east"),
    _C("cmd_vel_d_m_s", "m/s", "scripted pilot's velocity command down"),
    _C("cmd_yaw_rad", "rad", "scripted pilot's heading command"),
    _C("packets_sent", "", "state packets broadcast so far"),
)
"""The master's own truth log (``master.csv``)."""

FOLLOWER_COLUMNS: tuple[Column, ...] = (
    _C("t_s", "s", "host event-loop time of the own position fix used by this tick"),
    _C("tick_s", "s", "scheduled time of the control tick (host event-loop clock)"),
    _C("tick_lateness_s", "s", "how late the tick ran after its scheduled time"),
    _C("time_boot_ms", "ms", "own vehicle's time since boot of the fix"),
    _C("phase", "", "follower phase: start, takeoff, waiting, following, holding, landing, landed"),
    *_OWN_STATE,
    _C("yaw_rad", "rad", "own compass heading, wrapped to [-π, π)"),
    _C("slot_index", "", "formation slot assigned to this follower"),
    _C("offset_right_m", "m", "slot offset to the master's right (body frame)"),
    _C("offset_forward_m", "m", "slot offset ahead of the master (body frame)"),
    _C("offset_down_m", "m", "slot offset below the master"),
    _C("master_north_m", "m", "believed master position north (estimator, predicted to now)"),
    _C("master_east_m", "m", "believed master position east"),
    _C("master_down_m", "m", "believed master position down"),
    _C("master_vel_n_m_s", "m/s", "believed master velocity north"),
    _C("master_vel_e_m_s", "m/s", "believed master velocity east"),
    _C("master_vel_d_m_s", "m/s", "believed master velocity down"),
    _C("master_heading_rad", "rad", "believed master heading"),
    _C("master_heading_rate_rad_s", "rad/s", "believed master heading rate"),
    _C("frame_heading_rad", "rad", "formation frame heading at the fix's time (the slots' orientation)"),
    _C("frame_heading_rate_rad_s", "rad/s", "formation frame turn rate"),
    _C("slot_north_m", "m", "slot north from the believed master state"),
    _C("slot_east_m", "m", "slot east from the believed master state"),
    _C("slot_down_m", "m", "slot down from the believed master state"),
    _C("slot_vel_n_m_s", "m/s", "slot velocity north (feed-forward, includes ω × r)"),
    _C("slot_vel_e_m_s", "m/s", "slot velocity east"),
    _C("slot_vel_d_m_s", "m/s", "slot velocity down"),
    _C("belief_error_m", "m", "distance to the believed slot (the thesis' error)"),
    _C("cmd_vel_n_m_s", "m/s", "commanded velocity north (after limits; empty for position targets)"),
    _C("cmd_vel_e_m_s", "m/s", "commanded velocity east"),
    _C("cmd_vel_d_m_s", "m/s", "commanded velocity down"),
    _C("cmd_yaw_rad", "rad", "commanded heading"),
    _C("cmd_limited", "", "1 when a speed/accel/safety limit changed the command"),
    _C("safety_state", "", "safety layer state (ok, separation, geofence, lost_master, ...)"),
    _C("master_age_s", "s", "age of the latest accepted master packet at this tick"),
    _C("master_seq", "", "sequence number of the latest accepted master packet"),
    _C("packets_received", "", "master packets received so far"),
    _C("packets_rejected", "", "packets rejected so far (auth, stale, duplicate, malformed)"),
    _C("packets_lost", "", "packets missing from the sequence so far"),
    _C("packets_implausible", "", "master packets the plausibility gate refused so far (jumps, speeds, far)"),
    _C("sysid_collisions", "", "sysids heard in two roles so far (two vehicles sharing one MAV_SYSID)"),
    _C("commands_sent", "", "setpoints sent to the vehicle so far"),
    _C("nearest_vehicle_m", "m", "distance to the nearest other vehicle this follower knows of"),
)
"""A follower's log (``follower_<id>.csv``), one row per control tick."""


TRUTH_COLUMNS: tuple[Column, ...] = (
    _C("t_s", "s", "host event-loop time of the sample × the speed-up (the nodes' clock, as their t_s)"),
    _C("sim_time_s", "s", "simulated time of the sample"),
    _C("sysid", "", "the vehicle's MAVLink system id (a follower's log is follower_<sysid>.csv)"),
    _C("lat_deg", "deg", "true latitude (WGS84)"),
    _C("lon_deg", "deg", "true longitude (WGS84)"),
    _C("alt_rel_m", "m", "true altitude above home"),
    _C("north_m", "m", "true position north of the simulator's world home"),
    _C("east_m", "m", "true position east of the simulator's world home"),
    _C("down_m", "m", "true position below home"),
    _C("vel_n_m_s", "m/s", "true velocity north"),
    _C("vel_e_m_s", "m/s", "true velocity east"),
    _C("vel_d_m_s", "m/s", "true velocity down"),
    _C("armed", "", "1 when armed"),
    _C("landed", "", "1 when on the ground"),
)
"""The simulator's truth of every vehicle (``truth.csv``), a row per vehicle every 0.1 s simulated."""


def column_names(columns: Iterable[Column | str]) -> list[str]:
    """Names of a column list (columns may be :class:`Column` or plain strings)."""
    return [c.name if isinstance(c, Column) else str(c) for c in columns]


def columns_markdown(columns: Iterable[Column]) -> str:
    """A Markdown table ``| column | unit | meaning |`` of the given columns."""
    lines = ["| column | unit | meaning |", "|---|---|---|"]
    for c in columns:
        lines.append(f"| `{c.name}` | {c.unit or '–'} | {c.description} |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------- writing


def format_value(value: Any) -> str:
    """Compact text for a CSV cell: ints as ints, floats ``%.10g``, NaN/None/unformattable → ''."""
    try:
        if value is None:
            return ""
        if isinstance(value, bool | np.bool_):
            return "1" if value else "0"
        if isinstance(value, numbers.Integral):
            return str(int(value))
        if isinstance(value, numbers.Real):
            f = float(value)
            if math.isnan(f):
                return ""
            if math.isinf(f):
                return "inf" if f > 0 else "-inf"
            s = f"{f:.10g}"
            return "0" if s == "-0" else s
        if isinstance(value, str):
            return value
        if hasattr(value, "name") and isinstance(value.name, str):  # enums
            return value.name.lower()
        return str(value)
    except Exception:
        return ""


class CsvLog:
    """A CSV file with a header, written a row at a time; flushed at least every ``flush_interval_s`` of
    wall time and on close. ``row()`` never raises for bad values (see module docstring)."""

    def __init__(self, path: Path, columns: Sequence[Column | str], *, flush_interval_s: float = 1.0) -> None:
        self.path = Path(path)
        self.columns: list[str] = column_names(columns)
        if len(set(self.columns)) != len(self.columns):
            raise ValueError(f"{self.path}: duplicate column names")
        self._index = {c: i for i, c in enumerate(self.columns)}
        self._file: TextIO | None = open(self.path, "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._writer = csv.writer(self._file, lineterminator="\n")
        self._writer.writerow(self.columns)
        self._flush_interval_s = flush_interval_s
        self._last_flush_s = time.monotonic()
        self.rows_written = 0
        self.unknown_columns: set[str] = set()

    def row(self, **values: Any) -> None:
        """Write one row; missing columns are empty, unknown names are ignored (warned once each)."""
        if self._file is None:
            return
        cells = [""] * len(self.columns)
        for key, value in values.items():
            i = self._index.get(key)
            if i is None:
                if key not in self.unknown_columns:
                    self.unknown_columns.add(key)
                    log.warning("%s: ignoring unknown column %r", self.path.name, key)
                continue
            cells[i] = format_value(value)
        try:
            self._writer.writerow(cells)
            self.rows_written += 1
            now = time.monotonic()
            if now - self._last_flush_s >= self._flush_interval_s:
                self._file.flush()
                self._last_flush_s = now
        except (OSError, ValueError) as exc:  # disk full, closed file: log, never crash a flying node
            log.error("%s: cannot write row: %s", self.path, exc)

    def flush(self) -> None:
        if self._file is not None:
            try:
                self._file.flush()
            except OSError as exc:
                log.error("%s: cannot flush: %s", self.path, exc)

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if self._file is not None:
            f, self._file = self._file, None
            try:
                f.close()
            except OSError as exc:
                log.error("%s: cannot close: %s", self.path, exc)

    @property
    def closed(self) -> bool:
        return self._file is None

    def __enter__(self) -> CsvLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, set | frozenset | tuple):
        return list(obj)
    if hasattr(obj, "__dataclass_fields__"):
        from dataclasses import asdict

        return asdict(obj)
    return str(obj)


def _nan_to_none(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, np.floating) and not np.isfinite(obj):
        return None
    if isinstance(obj, Mapping):
        return {str(k): _nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_nan_to_none(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _nan_to_none(obj.tolist())
    return obj


_SAFE_NAME = re.compile(r"[^A-Za-z0-9_.-]+")


def check_writable_dir(directory: str | Path) -> None:
    """Create ``directory`` if needed and prove a file can be written in it; ``OSError`` with one clear
    line otherwise (an existing file, a read-only folder): checked before flying, not after."""
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise NotADirectoryError(f"{os.fspath(directory)!r} is an existing file, not a folder")
    probe = directory / f".write-probe-{os.getpid()}"
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OSError(f"folder {os.fspath(directory)!r} is not writable: {exc.strerror or exc}") from None


class RunFolder:
    """A run's output directory.

    ``RunFolder(root, name)`` creates ``root/<UTC timestamp>_<name>/`` (``20261212T112400Z_linear``; a
    ``-2``, ``-3``... suffix if it exists); ``RunFolder(directory)`` (no name) uses ``directory`` itself,
    creating it if needed.
    """

    def __init__(self, root: str | Path, name: str | None = None) -> None:
        root = Path(root)
        if root.exists() and not root.is_dir():
            raise NotADirectoryError(f"log folder {os.fspath(root)!r} is an existing file, not a folder")
        if name is None:
            self.directory = root
            self.directory.mkdir(parents=True, exist_ok=True)
        else:
            stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
            safe = _SAFE_NAME.sub("-", name).strip("-.") or "run"
            base = root / f"{stamp}_{safe}"
            candidate, k = base, 1
            while True:
                try:
                    candidate.mkdir(parents=True, exist_ok=False)
                    break
                except FileExistsError:
                    k += 1
                    candidate = base.with_name(f"{base.name}-{k}")
            self.directory = candidate
        self.logs: list[CsvLog] = []

    def path(self, filename: str) -> Path:
        """Path of a file in the run folder (a plain name, no directories)."""
        p = Path(filename)
        if p.is_absolute() or len(p.parts) != 1 or p.name in ("", ".", ".."):
            raise ValueError(f"run folder file name must be a plain name, got {filename!r}")
        return self.directory / p

    def write_json(self, name: str, obj: Any) -> Path:
        """Write ``obj`` as indented JSON (NaN → null, numpy types converted), atomically."""
        target = self.path(name)
        text = json.dumps(_nan_to_none(_to_plain(obj)), indent=2, default=_json_default, allow_nan=False)
        tmp = target.with_name(f".{target.name}.tmp{os.getpid()}")
        tmp.write_text(text + "\n", encoding="utf-8")
        os.replace(tmp, target)
        return target

    def csv(self, name: str, columns: Sequence[Column | str], *, flush_interval_s: float = 1.0) -> CsvLog:
        """Open a new CSV log in the folder (closed by :meth:`close` if not before)."""
        log_ = CsvLog(self.path(name), columns, flush_interval_s=flush_interval_s)
        self.logs.append(log_)
        return log_

    def close(self) -> None:
        """Close every CSV log opened here."""
        for log_ in self.logs:
            log_.close()

    def __enter__(self) -> RunFolder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"RunFolder({str(self.directory)!r})"


def _to_plain(obj: Any) -> Any:
    """Round-trip through json with the default hook so nested numpy values are converted first."""
    return json.loads(json.dumps(obj, default=_json_default, allow_nan=True))


# --------------------------------------------------------------------------------------------- reading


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


def _read_csv(path: Path) -> pd.DataFrame:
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
    master = _read_csv(master_path) if master_path.is_file() else None
    followers: dict[str, pd.DataFrame] = {}
    for f in sorted(d.glob("follower_*.csv"), key=lambda p: _natural_key(p.stem)):
        followers[f.stem.removeprefix("follower_")] = _read_csv(f)
    truth_path = d / TRUTH_LOG
    truth = _read_csv(truth_path) if truth_path.is_file() else None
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


# --------------------------------------------------------------------------------------------- summaries


def _ned(df: pd.DataFrame) -> np.ndarray:
    return df[["north_m", "east_m", "down_m"]].to_numpy(dtype=float)


def _col(df: pd.DataFrame, name: str, default: float = math.nan) -> np.ndarray:
    if name in df:
        return df[name].to_numpy(dtype=float)
    return np.full(len(df), default)


def _follower_offsets(
    df: pd.DataFrame, offsets: Mapping[str, Sequence[float]] | None, name: str
) -> tuple[np.ndarray, np.ndarray]:
    if offsets is not None and name in offsets:
        o = list(offsets[name])
        body = np.array([o[0], o[1]], dtype=float)
        down = np.full(len(df), float(o[2]) if len(o) > 2 else 0.0)
        return np.broadcast_to(body, (len(df), 2)).copy(), down
    body = np.column_stack([_col(df, "offset_right_m"), _col(df, "offset_forward_m")])
    down = np.nan_to_num(_col(df, "offset_down_m"), nan=0.0)
    return body, down


def truth_tracks(truth: pd.DataFrame | None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The truth record's track of every vehicle, ``{str(sysid): (t_s, ned_m)}`` sorted by time."""
    if (
        truth is None
        or truth.empty
        or not {"t_s", "sysid", "north_m", "east_m", "down_m"} <= set(truth.columns)
    ):
        return {}
    out = {}
    for sysid, rows in truth.groupby("sysid", sort=True):
        rows = rows.sort_values("t_s", kind="stable")
        out[str(int(sysid))] = (rows["t_s"].to_numpy(dtype=float), _ned(rows))
    return out


def continue_from_truth(
    tracks: Mapping[str, tuple[np.ndarray, np.ndarray]],
    truth: Mapping[str, tuple[np.ndarray, np.ndarray]],
    start_s: float,
    end_s: float,
    names: Iterable[str],
) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], dict[str, float]]:
    """``tracks`` with each of ``names`` whose track stops more than :data:`TRUTH_GAP_S` before ``end_s``
    continued by its truth samples after its last row, within ``[start_s, end_s]``. Returns the tracks and,
    per continued name, the time (``t_s``) from which its track comes from the truth."""
    out = dict(tracks)
    truth_from: dict[str, float] = {}
    for name in names:
        if name not in truth or name not in tracks:
            continue
        t, p = tracks[name]
        finite = t[np.isfinite(t)]
        last_s = float(finite.max()) if finite.size else -math.inf
        if last_s >= end_s - TRUTH_GAP_S:
            continue
        tt, tp = truth[name]
        after = (tt > last_s) & metrics.phase_mask(tt, start_s, end_s)
        if not after.any():
            continue
        out[name] = (np.concatenate([t, tt[after]]), np.concatenate([p.reshape(-1, 3), tp[after]]))
        truth_from[name] = float(tt[after][0])
    return out, truth_from


def summarize_run(
    run: Run,
    offsets: Mapping[str, Sequence[float]] | None = None,
    *,
    settle_threshold_m: float = 1.0,
    settle_hold_s: float = 5.0,
) -> dict[str, dict[str, Any]]:
    """Per-follower metrics over the master's mission phase, against the master's true log.

    ``offsets`` overrides a follower's ``(right_m, forward_m[, down_m])``; by default they are read from its
    log's ``offset_*`` columns, row by row. Keys per follower: ``rms_error_m, p95_error_m, max_error_m,
    mean_error_m, n_samples`` (3-D), ``rms_error_h_m, p95_error_h_m, max_error_h_m`` (horizontal),
    ``rms_error_frame_m, p95_error_frame_m, max_error_frame_m`` (against the formation frame's slot, when
    logged),
    ``belief_rms_error_m, belief_max_error_m`` (the thesis' measure), ``time_to_settle_s`` (first time the
    3-D error stays ≤ ``settle_threshold_m`` for ``settle_hold_s``), ``min_separation_m`` with
    ``min_separation_with`` and ``min_separation_t_s`` (closest approach to any other vehicle, master
    included, during the phase; a follower's track continued from ``run.truth`` where its log stopped, see
    :func:`continue_from_truth`), ``separation_truth_from_t_s`` (when its own track in the separation turns
    to the truth, None if its log covers the phase) and ``separation_end_t_s`` (where its track ends),
    ``mission_start_s, mission_end_s``, and packet counters when logged.
    """
    if run.master is None:
        raise RunLogError(f"{run.directory}: no {MASTER_LOG}: the metrics need the master's truth")
    m = run.master
    for col in ("t_s", "north_m", "east_m", "down_m", "heading_rad"):
        if col not in m:
            raise RunLogError(f"{run.directory / MASTER_LOG}: missing column {col!r}")
    interval = run.mission_interval_s()
    if interval is None:
        raise RunLogError(f"{run.directory / MASTER_LOG}: no rows with phase == {MISSION_PHASE!r}")
    start_s, end_s = interval
    mt, mp, mh = m["t_s"].to_numpy(dtype=float), _ned(m), m["heading_rad"].to_numpy(dtype=float)
    order = np.argsort(mt, kind="stable")
    mt, mp, mh = mt[order], mp[order], mh[order]

    tracks: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    mm = metrics.phase_mask(mt, start_s, end_s)
    tracks["master"] = (mt[mm], mp[mm])
    windows: dict[str, pd.DataFrame] = {}
    for name, df in run.followers.items():
        if "t_s" not in df or not {"north_m", "east_m", "down_m"} <= set(df.columns):
            raise RunLogError(f"{run.directory / follower_log_name(name)}: missing t_s or NED columns")
        df = df.sort_values("t_s", kind="stable")
        w = df[metrics.phase_mask(df["t_s"].to_numpy(dtype=float), start_s, end_s)]
        windows[name] = w
        tracks[name] = (w["t_s"].to_numpy(dtype=float), _ned(w))

    truth = truth_tracks(run.truth)
    sep_tracks, truth_from = continue_from_truth(tracks, truth, start_s, end_s, windows)
    out: dict[str, dict[str, Any]] = {}
    for name, w in windows.items():
        ft, fp = tracks[name]
        body, down = _follower_offsets(w, offsets, name)
        e3 = metrics.slot_error_m(mt, mp, mh, ft, fp, body, down)
        eh = metrics.slot_error_m(mt, mp, mh, ft, fp, body, down, horizontal=True)
        s: dict[str, Any] = dict(metrics.summarize_errors(e3))
        sh = metrics.summarize_errors(eh)
        s["rms_error_h_m"] = sh["rms_error_m"]
        s["p95_error_h_m"] = sh["p95_error_m"]
        s["max_error_h_m"] = sh["max_error_m"]
        if "belief_error_m" in w:
            sb = metrics.summarize_errors(w["belief_error_m"].to_numpy(dtype=float))
        elif {"slot_north_m", "slot_east_m", "slot_down_m"} <= set(w.columns):
            slot = w[["slot_north_m", "slot_east_m", "slot_down_m"]].to_numpy(dtype=float)
            sb = metrics.summarize_errors(metrics.belief_error_m(fp, slot))
        else:
            sb = metrics.summarize_errors([])
        if "frame_heading_rad" in w and w["frame_heading_rad"].notna().any():
            ef = metrics.frame_slot_error_m(
                mt, mp, ft, fp, w["frame_heading_rad"].to_numpy(dtype=float), body, down
            )
            sf = metrics.summarize_errors(ef)
            s["rms_error_frame_m"] = sf["rms_error_m"]
            s["p95_error_frame_m"] = sf["p95_error_m"]
            s["max_error_frame_m"] = sf["max_error_m"]
        s["belief_rms_error_m"] = sb["rms_error_m"]
        s["belief_max_error_m"] = sb["max_error_m"]
        s["time_to_settle_s"] = metrics.time_to_settle_s(ft, e3, settle_threshold_m, settle_hold_s)
        sep, pair, sep_t = metrics.min_separation_m(sep_tracks, involving=name)
        s["min_separation_m"] = sep
        s["min_separation_with"] = None if pair is None else (pair[1] if pair[0] == name else pair[0])
        s["min_separation_t_s"] = sep_t
        s["separation_truth_from_t_s"] = truth_from.get(name)
        sep_t_own = sep_tracks[name][0]
        sep_t_own = sep_t_own[np.isfinite(sep_t_own)]
        s["separation_end_t_s"] = float(sep_t_own.max()) if sep_t_own.size else math.nan
        s["mission_start_s"] = start_s
        s["mission_end_s"] = end_s
        for counter in (
            "packets_received",
            "packets_rejected",
            "packets_lost",
            "packets_implausible",
            "sysid_collisions",
            "commands_sent",
        ):
            if counter in w and w[counter].notna().any():
                s[counter] = int(w[counter].dropna().iloc[-1])
        if "master_age_s" in w and w["master_age_s"].notna().any():
            s["p99_master_age_s"] = float(np.nanpercentile(w["master_age_s"].to_numpy(dtype=float), 99))
        out[name] = s
    return out


# --------------------------------------------------------------------------------------------- thesis export


def thesis_table(master: pd.DataFrame, follower: pd.DataFrame, *, mission_only: bool = True) -> pd.DataFrame:
    import pandas as pd

    """The thesis' columns for one follower, a row per follower log row.

    ``Tiempo`` ms since the master's mission start (or the first row), ``Distancia`` 3-D follower–master
    distance m, ``Error`` 3-D slot error against the master's truth m, ``*_track`` course over ground deg
    [0, 360), ``*_heading`` rad, lat/lon deg (the master's interpolated at the follower's times).
    """
    mt = master["t_s"].to_numpy(dtype=float)
    order = np.argsort(mt, kind="stable")
    m = master.iloc[order]
    mt = mt[order]
    mp, mh = _ned(m), m["heading_rad"].to_numpy(dtype=float)
    f = follower.sort_values("t_s", kind="stable")
    start_s = float(np.nanmin(f["t_s"])) if len(f) else 0.0
    if "phase" in m and in_mission(m["phase"]).any():
        mission_t = mt[in_mission(m["phase"])]
        start_s = float(mission_t.min())
        if mission_only:
            f = f[metrics.phase_mask(f["t_s"].to_numpy(dtype=float), start_s, float(mission_t.max()))]
    ft = f["t_s"].to_numpy(dtype=float)
    fp = _ned(f)
    body = np.column_stack([_col(f, "offset_right_m"), _col(f, "offset_forward_m")])
    down = np.nan_to_num(_col(f, "offset_down_m"), nan=0.0)
    err = metrics.slot_error_m(mt, mp, mh, ft, fp, body, down)
    dist = metrics.distance_m(mt, mp, ft, fp)
    _, m_heading = metrics.interpolate_pose(mt, mp, mh, ft)

    def at(col: str) -> np.ndarray:
        return np.interp(ft, mt, _col(m, col)) if len(mt) else np.full(len(ft), math.nan)

    m_track = metrics.track_deg(at("vel_n_m_s"), at("vel_e_m_s"))
    f_track = metrics.track_deg(_col(f, "vel_n_m_s"), _col(f, "vel_e_m_s"))
    return pd.DataFrame(
        {
            "Tiempo": np.round((ft - start_s) * 1000.0),
            "Distancia": dist,
            "Error": err,
            "Master_track": m_track,
            "Master_heading": m_heading,
            "Esclavo_track": f_track,
            "Esclavo_heading": _col(f, "yaw_rad"),
            "Master_lat": at("lat_deg"),
            "Master_lon": at("lon_deg"),
            "Esclavo_lat": _col(f, "lat_deg"),
            "Esclavo_lon": _col(f, "lon_deg"),
        }
    )


def write_thesis_csv(
    path: str | Path, master: pd.DataFrame, follower: pd.DataFrame, *, mission_only: bool = True
) -> Path:
    """Write :func:`thesis_table` as the thesis' semicolon-separated CSV (decimal point '.', ``Tiempo`` an
    integer of ms, empty cells for NaN)."""
    table = thesis_table(master, follower, mission_only=mission_only)
    buf = io.StringIO()
    w = csv.writer(buf, delimiter=";", lineterminator="\n")
    w.writerow(THESIS_COLUMNS)
    for row in table.itertuples(index=False):
        cells = [format_value(v) for v in row]
        cells[0] = format_value(int(row[0])) if math.isfinite(row[0]) else ""
        w.writerow(cells)
    p = Path(path)
    p.write_text(buf.getvalue(), encoding="utf-8")
    return p


def summarize_turns(run: Run) -> list[dict[str, float]]:
    """The formation's turns during the mission (:func:`metrics.formation_turns`): when the frame turned
    (``start_s``/``end_s`` since the mission's start), how long the swarm took to re-form within 1 m of the
    frame's slots, and the closest approach meanwhile."""
    if run.master is None or not run.followers:
        return []
    interval = run.mission_interval_s()
    if interval is None:
        return []
    m = run.master
    mt, mp = m["t_s"].to_numpy(dtype=float), _ned(m)
    order = np.argsort(mt, kind="stable")
    mt, mp = mt[order], mp[order]
    start_s, end_s = interval
    mm = metrics.phase_mask(mt, start_s, end_s)
    tracks: dict[str, tuple[np.ndarray, np.ndarray]] = {"master": (mt[mm], mp[mm])}
    errors: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    rate_log: tuple[np.ndarray, np.ndarray] | None = None
    for name, df in sorted(run.followers.items()):
        if "frame_heading_rad" not in df:
            return []
        df = df.sort_values("t_s", kind="stable")
        w = df[metrics.phase_mask(df["t_s"].to_numpy(dtype=float), start_s, end_s)]
        ft, fp = w["t_s"].to_numpy(dtype=float), _ned(w)
        body, down = _follower_offsets(w, None, name)
        psi = w["frame_heading_rad"].to_numpy(dtype=float)
        errors[name] = (ft, metrics.frame_slot_error_m(mt, mp, ft, fp, psi, body, down, horizontal=True))
        tracks[name] = (ft, fp)
        if rate_log is None:
            rate_log = (ft, w["frame_heading_rate_rad_s"].to_numpy(dtype=float))
    assert rate_log is not None
    tracks, _ = continue_from_truth(tracks, truth_tracks(run.truth), start_s, end_s, run.followers)
    turns = metrics.formation_turns(rate_log[0], rate_log[1], errors, tracks)
    for turn in turns:  # times since the mission's start, as the rest of the summary reads
        turn["start_s"] -= start_s
        turn["end_s"] -= start_s
    return turns


def write_run_outputs(run_dir: str | Path, settings: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """After a run: summarize it, write ``summary.json`` (``{"settings": ..., "followers": {...}}``) and one
    ``thesis_<id>.csv`` per follower. Returns the summary dict."""
    folder = RunFolder(run_dir)
    run = load_run(folder.directory)
    followers = summarize_run(run)
    summary = {"settings": dict(settings or {}), "followers": followers, "turns": summarize_turns(run)}
    folder.write_json(SUMMARY_JSON, summary)
    assert run.master is not None  # summarize_run raised otherwise
    for name, df in run.followers.items():
        write_thesis_csv(folder.path(f"thesis_{name}.csv"), run.master, df)
    write_parquet_copies(folder.directory)
    return summary


def parquet_available() -> bool:
    """True when pandas has a Parquet engine (pyarrow or fastparquet)."""
    import importlib.util

    return any(importlib.util.find_spec(m) is not None for m in ("pyarrow", "fastparquet"))


def write_parquet_copies(run_dir: str | Path) -> list[Path]:
    """A ``.parquet`` copy of ``master.csv`` and every ``follower_<id>.csv`` when a Parquet engine is
    installed (else nothing). Returns the files written."""
    if not parquet_available():
        return []
    d = Path(run_dir)
    written = []
    for f in [d / MASTER_LOG, *sorted(d.glob("follower_*.csv"))]:
        if f.is_file():
            target = f.with_suffix(".parquet")
            _read_csv(f).to_parquet(target, index=False)
            written.append(target)
    return written
