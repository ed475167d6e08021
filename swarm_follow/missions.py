"""Master flights: CSV "pilot tracks" (flown in GUIDED) and QGC WPL 110 waypoint files (flown in AUTO).

The two file formats, their rules and how a mission is found by name: ``docs/design/missions.md``.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from swarm_follow.core.geo import wrap_pi

FloatArray = npt.NDArray[np.float64]

MISSIONS_DIR: Path = Path(__file__).resolve().parents[1] / "missions"
"""The shipped missions folder (the repository's ``missions/``, next to the package)."""

PILOT_TRACK_COLUMNS: tuple[str, ...] = ("time_s", "vel_n_m_s", "vel_e_m_s", "vel_d_m_s", "yaw_deg")
"""The exact header of a pilot track CSV."""

MAX_SPEED_M_S = 30.0
"""Sanity bound on a pilot track row's 3-D speed: beyond it the file is surely wrong."""
MAX_MISSION_BYTES = 5_000_000
"""A mission file larger than this (5 MB) is refused before it is read."""
MAX_MISSION_ROWS = 100_000
"""Most data rows (pilot track) or items (waypoints) a mission may have."""
MAX_DURATION_S = 3 * 3600.0
"""Longest pilot track (3 h: beyond any copter's battery)."""
MAX_WAYPOINT_ALT_M = 10_000.0
"""Largest |altitude| of a waypoint, m."""

MAX_YAW_RATE_DEG_S = 360.0
"""Sanity bound on the yaw rate implied by two consecutive rows."""

WPL_HEADER = "QGC WPL 110"

MISSION_FRAMES: dict[int, str] = {
    0: "GLOBAL",
    2: "MISSION",
    3: "GLOBAL_RELATIVE_ALT",
    5: "GLOBAL_INT",
    6: "GLOBAL_RELATIVE_ALT_INT",
    10: "GLOBAL_TERRAIN_ALT",
    11: "GLOBAL_TERRAIN_ALT_INT",
}
"""MAV_FRAME values allowed in a waypoint file."""

SUFFIXES: tuple[str, ...] = (".csv", ".waypoints", ".txt")


class MissionError(ValueError):
    """A mission file is missing or malformed. The message is one line: ``file:line: problem``."""

    def __init__(self, path: str | Path, problem: str, line: int | None = None) -> None:
        self.path = str(path)
        self.line = line
        self.problem = problem
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {problem}")


def _mav_cmd_names() -> dict[int, str]:
    try:
        from pymavlink.dialects.v20 import ardupilotmega as mav

        return {
            int(k): str(v.name) for k, v in mav.enums["MAV_CMD"].items() if not v.name.endswith("ENUM_END")
        }
    except Exception:  # pragma: no cover - pymavlink is a dependency; keep a minimal table anyway
        return {16: "MAV_CMD_NAV_WAYPOINT", 20: "MAV_CMD_NAV_RETURN_TO_LAUNCH", 21: "MAV_CMD_NAV_LAND",
                22: "MAV_CMD_NAV_TAKEOFF"}  # fmt: skip


MAV_CMD_NAMES: dict[int, str] = _mav_cmd_names()
"""Known MAV_CMD values → names (from pymavlink's ardupilotmega dialect)."""


def _readonly(a: npt.ArrayLike) -> FloatArray:
    out = np.array(a, dtype=np.float64)
    out.setflags(write=False)
    return out


class PredictedTrack(NamedTuple):
    """The track an ideal vehicle flying a pilot track would follow."""

    t_s: FloatArray
    """Sample times, s, shape (K,)."""
    ned_m: FloatArray
    """NED positions relative to the start point, m, shape (K, 3)."""
    yaw_rad: FloatArray
    """Commanded compass heading, wrapped to [-π, π), shape (K,)."""


@dataclass(frozen=True, eq=False)
class PilotTrack:
    """A CSV pilot track: velocity + yaw commands, linearly interpolated between rows (see module doc)."""

    name: str
    path: Path | None
    time_s: FloatArray
    """Row times, s, shape (K,), starting at 0, strictly increasing."""
    vel_ned_m_s: FloatArray
    """Commanded NED velocity per row, m/s, shape (K, 3)."""
    yaw_deg: FloatArray
    """Commanded heading per row as written (not wrapped), degrees, shape (K,)."""
    comments: tuple[str, ...] = field(default=())
    """The file's comment lines (without the leading '#')."""

    @property
    def duration_s(self) -> float:
        """Time of the last row, s."""
        return float(self.time_s[-1])

    @property
    def max_speed_m_s(self) -> float:
        """Largest 3-D commanded speed, m/s (rows are vertices of the interpolation, so this is exact)."""
        return float(np.max(np.linalg.norm(self.vel_ned_m_s, axis=1)))

    @property
    def max_horizontal_speed_m_s(self) -> float:
        """Largest horizontal commanded speed, m/s."""
        return float(np.max(np.linalg.norm(self.vel_ned_m_s[:, :2], axis=1)))

    @property
    def max_yaw_rate_deg_s(self) -> float:
        """Largest commanded yaw rate between rows, deg/s."""
        return float(np.max(np.abs(np.diff(self.yaw_deg) / np.diff(self.time_s))))

    def command_at(self, t_s: float) -> tuple[float, float, float, float]:
        """The command at time ``t_s`` (s since the track started): ``(vel_n_m_s, vel_e_m_s, vel_d_m_s, yaw_rad)``.

        Linear interpolation between rows; before 0 the first row; after the end zero velocity and the last
        yaw. ``yaw_rad`` is wrapped to [-π, π).
        """
        t = float(t_s)
        if not math.isfinite(t):
            raise ValueError(f"command_at: t_s must be finite, got {t_s!r}")
        if t > self.duration_s:
            return 0.0, 0.0, 0.0, wrap_pi(math.radians(float(self.yaw_deg[-1])))
        ts = self.time_s
        vn = float(np.interp(t, ts, self.vel_ned_m_s[:, 0]))
        ve = float(np.interp(t, ts, self.vel_ned_m_s[:, 1]))
        vd = float(np.interp(t, ts, self.vel_ned_m_s[:, 2]))
        yaw = float(np.interp(t, ts, self.yaw_deg))
        return vn, ve, vd, wrap_pi(math.radians(yaw))

    def predicted_track(
        self, dt_s: float = 0.1, start_ned_m: Sequence[float] = (0.0, 0.0, 0.0)
    ) -> PredictedTrack:
        """Integrate the commanded velocity into positions, sampled every ``dt_s`` from 0 to the end.

        The sample grid is merged with the row times, so the trapezoid rule is exact for the piecewise-linear
        velocity; the returned samples are those on the regular grid plus the final time.
        """
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f"predicted_track: dt_s must be a positive number, got {dt_s!r}")
        grid = np.arange(0.0, self.duration_s, dt_s)
        grid = np.append(grid, self.duration_s)
        fine = np.union1d(grid, self.time_s)
        vel = np.column_stack([np.interp(fine, self.time_s, self.vel_ned_m_s[:, i]) for i in range(3)])
        dt = np.diff(fine)[:, None]
        steps = 0.5 * (vel[1:] + vel[:-1]) * dt
        pos = np.vstack([np.zeros((1, 3)), np.cumsum(steps, axis=0)]) + np.asarray(start_ned_m, dtype=float)
        idx = np.searchsorted(fine, grid)
        yaw_deg = np.interp(grid, self.time_s, self.yaw_deg)
        yaw_rad = wrap_pi(np.radians(yaw_deg))
        return PredictedTrack(grid, pos[idx], yaw_rad)


MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_TAKEOFF = 22


@dataclass(frozen=True)
class MissionItem:
    """One mission item, as a QGC WPL 110 line and MISSION_ITEM carry it (MAV_FRAME / MAV_CMD numbers as
    MAVLink defines them): the one mission item type of the project (files, the link's upload).

    For global frames ``param5``/``param6`` are latitude/longitude in degrees and ``param7`` the altitude in
    metres (relative to home for ``MAV_FRAME_GLOBAL_RELATIVE_ALT``; :attr:`lat_deg`, :attr:`lon_deg` and
    :attr:`alt_m` name them); the link sends them as 1e-7 degree integers in MISSION_ITEM_INT. For local
    frames x/y are metres (sent ×1e4), for ``MAV_FRAME_MISSION`` plain values. ``seq`` is the item's number
    in its file; an upload numbers the items by their place in the sequence (ArduPilot: item 0 is home).
    """

    seq: int = 0
    frame: int = MAV_FRAME_GLOBAL_RELATIVE_ALT
    """MAV_FRAME of the coordinates."""
    command: int = MAV_CMD_NAV_WAYPOINT
    """MAV_CMD id, e.g. ``MAV_CMD_NAV_WAYPOINT`` (16)."""
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    param5: float = 0.0
    """Latitude in degrees for global frames (x otherwise)."""
    param6: float = 0.0
    """Longitude in degrees for global frames (y otherwise)."""
    param7: float = 0.0
    """Altitude in metres for global frames (z otherwise)."""
    autocontinue: int = 1
    current: int = 0

    @property
    def lat_deg(self) -> float:
        """``param5``: the latitude in degrees (global frames)."""
        return self.param5

    @property
    def lon_deg(self) -> float:
        """``param6``: the longitude in degrees (global frames)."""
        return self.param6

    @property
    def alt_m(self) -> float:
        """``param7``: the altitude in metres (global frames)."""
        return self.param7

    @property
    def command_name(self) -> str:
        """The MAV_CMD name, e.g. ``MAV_CMD_NAV_WAYPOINT``."""
        return MAV_CMD_NAMES.get(self.command, str(self.command))

    @classmethod
    def waypoint(
        cls, lat_deg: float, lon_deg: float, alt_rel_m: float, *, hold_s: float = 0.0
    ) -> MissionItem:
        """A NAV_WAYPOINT at a position, altitude relative to home."""
        return cls(
            command=MAV_CMD_NAV_WAYPOINT, param1=hold_s, param5=lat_deg, param6=lon_deg, param7=alt_rel_m
        )

    @classmethod
    def takeoff(cls, alt_rel_m: float) -> MissionItem:
        """A NAV_TAKEOFF to an altitude relative to home (the copter climbs where it stands)."""
        return cls(command=MAV_CMD_NAV_TAKEOFF, param7=alt_rel_m)


@dataclass(frozen=True)
class WaypointMission:
    """A QGC WPL 110 mission; ``items[0]`` is home."""

    name: str
    path: Path | None
    items: tuple[MissionItem, ...]

    @property
    def home(self) -> MissionItem:
        """Item 0, the home position."""
        return self.items[0]

    def mission_items_int(self, *, include_home: bool = True) -> list[dict[str, Any]]:
        """The fields of MISSION_ITEM_INT for each item (without target ids): ``seq, frame, command, current,
        autocontinue, param1..4, x, y, z, mission_type`` with ``x``/``y`` the latitude/longitude as 1e-7 degree
        integers and ``z`` the altitude in metres. ArduPilot expects home as seq 0 (it overwrites it);
        ``include_home=False`` drops it and renumbers from 0.
        """
        items = self.items if include_home else self.items[1:]
        out = []
        for i, it in enumerate(items):
            out.append(
                {
                    "seq": i,
                    "frame": it.frame,
                    "command": it.command,
                    "current": it.current,
                    "autocontinue": it.autocontinue,
                    "param1": it.param1,
                    "param2": it.param2,
                    "param3": it.param3,
                    "param4": it.param4,
                    "x": round(it.lat_deg * 1e7),
                    "y": round(it.lon_deg * 1e7),
                    "z": it.alt_m,
                    "mission_type": 0,
                }
            )
        return out


Mission = PilotTrack | WaypointMission


# --------------------------------------------------------------------------------------------- reading


def _read_lines(path: Path) -> list[str]:
    if not path.exists():
        raise MissionError(path, "no such mission file")
    if not path.is_file():
        raise MissionError(path, "not a file")
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise MissionError(path, f"cannot read: {exc.strerror}") from None
    if size > MAX_MISSION_BYTES:
        raise MissionError(
            path, f"file is {size} bytes, more than the {MAX_MISSION_BYTES} a mission may have"
        )
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MissionError(path, f"not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise MissionError(path, f"cannot read: {exc.strerror}") from None
    if not text.strip():
        raise MissionError(path, "file is empty")
    return text.splitlines()


def _number(path: Path, line_no: int, column: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise MissionError(path, f"{column} is not a number: {text!r}", line_no) from None
    if not math.isfinite(value):
        raise MissionError(path, f"{column} is not finite: {text!r}", line_no)
    return value


def _integer(path: Path, line_no: int, column: str, text: str) -> int:
    value = _number(path, line_no, column, text)
    if value != int(value):
        raise MissionError(path, f"{column} is not an integer: {text!r}", line_no)
    return int(value)


def load_pilot_track(path: str | Path) -> PilotTrack:
    """Read a pilot track CSV (format in the module docstring); raises :class:`MissionError`."""
    p = Path(path)
    lines = _read_lines(p)
    header: list[str] | None = None
    rows: list[tuple[int, list[float]]] = []
    comments: list[str] = []
    for line_no, raw in enumerate(lines, start=1):
        stripped = raw.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            comments.append(stripped[1:].strip())
            continue
        try:
            cells = [c.strip() for c in next(csv.reader([stripped]))]
        except csv.Error as exc:
            raise MissionError(p, f"not a CSV line: {exc}", line_no) from None
        if header is None:
            if tuple(cells) != PILOT_TRACK_COLUMNS:
                raise MissionError(
                    p, f"bad header {','.join(cells)!r}, expected {','.join(PILOT_TRACK_COLUMNS)!r}", line_no
                )
            header = cells
            continue
        if len(cells) != len(PILOT_TRACK_COLUMNS):
            raise MissionError(p, f"expected {len(PILOT_TRACK_COLUMNS)} columns, got {len(cells)}", line_no)
        values = [
            _number(p, line_no, col, cell) for col, cell in zip(PILOT_TRACK_COLUMNS, cells, strict=True)
        ]
        t_s, vn, ve, vd, yaw = values
        if not rows:
            if t_s != 0.0:
                raise MissionError(p, f"the first row's time_s must be 0, got {cells[0]!r}", line_no)
        else:
            prev_line, prev = rows[-1]
            if t_s <= prev[0]:
                raise MissionError(
                    p,
                    f"time_s {t_s:g} is not after the previous row's {prev[0]:g} (line {prev_line})",
                    line_no,
                )
            yaw_rate = abs(yaw - prev[4]) / (t_s - prev[0])
            if yaw_rate > MAX_YAW_RATE_DEG_S:
                raise MissionError(
                    p,
                    f"yaw changes at {yaw_rate:.0f} deg/s since line {prev_line}, above the sanity bound "
                    f"{MAX_YAW_RATE_DEG_S:g} deg/s (yaw is interpolated as written, not the short way)",
                    line_no,
                )
        speed = math.sqrt(vn * vn + ve * ve + vd * vd)
        if speed > MAX_SPEED_M_S:
            raise MissionError(
                p, f"speed {speed:.1f} m/s is above the sanity bound {MAX_SPEED_M_S:g} m/s", line_no
            )
        rows.append((line_no, values))
        if len(rows) > MAX_MISSION_ROWS:
            raise MissionError(p, f"more than {MAX_MISSION_ROWS} data rows", line_no)
        if values[0] > MAX_DURATION_S:
            raise MissionError(
                p, f"time_s {values[0]:g} is beyond the {MAX_DURATION_S:g} s a flight may last", line_no
            )
    if header is None:
        raise MissionError(p, f"no header line (expected {','.join(PILOT_TRACK_COLUMNS)!r})")
    if len(rows) < 2:
        raise MissionError(p, f"needs at least 2 data rows, got {len(rows)}")
    data = np.array([r for _, r in rows], dtype=np.float64)
    return PilotTrack(
        name=p.stem,
        path=p,
        time_s=_readonly(data[:, 0]),
        vel_ned_m_s=_readonly(data[:, 1:4]),
        yaw_deg=_readonly(data[:, 4]),
        comments=tuple(comments),
    )


def load_waypoints(path: str | Path) -> WaypointMission:
    """Read a QGC WPL 110 file; raises :class:`MissionError`."""
    p = Path(path)
    lines = _read_lines(p)
    first = lines[0].strip()
    if first.split() != WPL_HEADER.split():
        raise MissionError(p, f"bad header {first!r}, expected {WPL_HEADER!r}", 1)
    items: list[MissionItem] = []
    names = (
        "seq",
        "current",
        "frame",
        "command",
        "param1",
        "param2",
        "param3",
        "param4",
        "lat",
        "lon",
        "alt",
    )
    for line_no, raw in enumerate(lines[1:], start=2):
        if not raw.strip():
            continue
        cells = raw.strip().split("\t")
        if len(cells) != 12:
            cells = raw.split()  # tolerate space-separated files
        if len(cells) != 12:
            raise MissionError(p, f"expected 12 tab-separated fields, got {len(cells)}", line_no)
        seq, current, frame, command = (
            _integer(p, line_no, n, c) for n, c in zip(names[:4], cells[:4], strict=True)
        )
        p1, p2, p3, p4, lat, lon, alt = (
            _number(p, line_no, n, c) for n, c in zip(names[4:], cells[4:11], strict=True)
        )
        autocontinue = _integer(p, line_no, "autocontinue", cells[11])
        if seq != len(items):
            raise MissionError(p, f"seq {seq} out of order, expected {len(items)}", line_no)
        if frame not in MISSION_FRAMES:
            known = ", ".join(f"{k} ({v})" for k, v in MISSION_FRAMES.items())
            raise MissionError(p, f"unknown frame {frame}, expected one of {known}", line_no)
        if command not in MAV_CMD_NAMES:
            raise MissionError(p, f"unknown command {command} (not a MAV_CMD)", line_no)
        if current not in (0, 1):
            raise MissionError(p, f"current must be 0 or 1, got {current}", line_no)
        if autocontinue not in (0, 1):
            raise MissionError(p, f"autocontinue must be 0 or 1, got {autocontinue}", line_no)
        if not -90.0 <= lat <= 90.0:
            raise MissionError(p, f"latitude {lat:g} outside [-90, 90]", line_no)
        if not -180.0 <= lon <= 180.0:
            raise MissionError(p, f"longitude {lon:g} outside [-180, 180]", line_no)
        if not abs(alt) <= MAX_WAYPOINT_ALT_M:
            raise MissionError(p, f"altitude {alt:g} m outside ±{MAX_WAYPOINT_ALT_M:g} m", line_no)
        items.append(MissionItem(seq, frame, command, p1, p2, p3, p4, lat, lon, alt, autocontinue, current))
        if len(items) > MAX_MISSION_ROWS:
            raise MissionError(p, f"more than {MAX_MISSION_ROWS} mission items", line_no)
    if not items:
        raise MissionError(p, "no mission items (item 0, home, is required)")
    if len(items) == 1:
        raise MissionError(p, "only item 0 (home): nothing to fly")
    return WaypointMission(name=p.stem, path=p, items=tuple(items))


def find_mission(name_or_path: str | Path) -> Path:
    """Resolve a mission: an existing path as is; a bare name (``upv_followme`` or ``upv_followme.csv``) in
    :data:`MISSIONS_DIR`. Raises :class:`MissionError` listing the shipped names when nothing matches."""
    p = Path(name_or_path)
    if p.exists():
        return p
    is_bare = len(p.parts) == 1
    if is_bare:
        candidates = [MISSIONS_DIR / p.name] if p.suffix in SUFFIXES else []
        candidates += [MISSIONS_DIR / (p.name + s) for s in SUFFIXES]
        for c in candidates:
            if c.is_file():
                return c
        shipped = ", ".join(shipped_missions()) or "none"
        raise MissionError(p, f"no such mission file or shipped mission (shipped: {shipped})")
    raise MissionError(p, "no such mission file")


def shipped_missions() -> list[str]:
    """Names of the missions shipped in :data:`MISSIONS_DIR` (sorted)."""
    if not MISSIONS_DIR.is_dir():
        return []
    return sorted(
        f.stem for f in MISSIONS_DIR.iterdir() if f.suffix in (".csv", ".waypoints") and f.is_file()
    )


def load_mission(name_or_path: str | Path) -> Mission:
    """Load a mission by extension: ``.csv`` pilot track, ``.waypoints`` (or ``.txt`` with the WPL header)
    waypoint mission. Bare names are resolved with :func:`find_mission`."""
    p = find_mission(name_or_path)
    suffix = p.suffix.lower()
    if suffix == ".csv":
        return load_pilot_track(p)
    if suffix == ".waypoints":
        return load_waypoints(p)
    if suffix == ".txt":
        lines = _read_lines(p)
        if lines[0].strip().startswith("QGC WPL"):
            return load_waypoints(p)
        raise MissionError(p, f"a .txt mission must be a waypoint file starting with {WPL_HEADER!r}", 1)
    raise MissionError(p, f"unknown mission format {p.suffix!r} (expected .csv, .waypoints or .txt)")


# --------------------------------------------------------------------------------------------- writing


def _fmt(v: float) -> str:
    s = f"{v:.6f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def write_pilot_track(
    path: str | Path,
    time_s: Iterable[float],
    vel_ned_m_s: Iterable[Sequence[float]],
    yaw_deg: Iterable[float],
    comments: Iterable[str] = (),
) -> Path:
    """Write a pilot track CSV (comments first, then the header and one row per time). Returns the path."""
    p = Path(path)
    lines = [f"# {c}".rstrip() for c in comments]
    lines.append(",".join(PILOT_TRACK_COLUMNS))
    for t, v, y in zip(time_s, vel_ned_m_s, yaw_deg, strict=True):
        lines.append(",".join(_fmt(float(x)) for x in (t, v[0], v[1], v[2], y)))
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p


def write_waypoints(path: str | Path, items: Iterable[MissionItem]) -> Path:
    """Write a QGC WPL 110 file. Returns the path."""
    p = Path(path)
    lines = [WPL_HEADER]
    for it in items:
        fields = [it.seq, it.current, it.frame, it.command]
        nums = [it.param1, it.param2, it.param3, it.param4]
        pos = [f"{it.lat_deg:.8f}", f"{it.lon_deg:.8f}", f"{it.alt_m:.6f}"]
        lines.append("\t".join([*map(str, fields), *(f"{x:.8f}" for x in nums), *pos, str(it.autocontinue)]))
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p
