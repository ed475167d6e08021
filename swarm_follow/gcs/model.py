"""Pure arithmetic behind the ground station's screen: no sockets, no clocks, no textual.

Link health
-----------
A vehicle's link is judged by the age of its latest HEARTBEAT (ArduPilot sends 1 Hz):
``ok`` below ``amber_after_s``, ``amber`` up to ``stale_after_s``, then ``red`` (the row is *stale*: its
numbers are old and it may have lost the link). :func:`link_level`.

Broadcast packet rate and loss
------------------------------
:class:`~swarm_follow.core.rxstats.SeqStats` (shared with the follower, which reports the master's reception it
sees in its own packets). These are the figures *the ground station* hears; a follower near the master may
hear better or worse.

Slot error and formation RMS
----------------------------
A follower's slot is the master's position plus its body-frame slot offset rotated by the formation frame's
heading ψ (:func:`swarm_follow.core.formations.body_to_ned`); its slot error is the horizontal distance from
there, on the ground station's telemetry (GLOBAL_POSITION_INT of both vehicles). The frame is the one the
followers fly (:mod:`swarm_follow.core.formation_frame`), computed from the master's broadcast packets when the
ground station hears them (``--broadcast``); without them, the master's own compass heading
(GLOBAL_POSITION_INT's, the Euler yaw: it swings ±1–2° with the tilt at corners, and far slots with it). :class:`RmsWindow` keeps (time, error) samples of
all followers for the last ``window_s`` (10 s) and returns ``sqrt(mean(error²))``.

Plan view
---------
:func:`render_plan` rasterises marks (vehicles, slots, trail points) onto a ``width × height`` character
grid centred on the master, north up, east right. A terminal cell is about twice as tall as wide, so a row
spans two columns' worth of metres (``m_per_row = 2·m_per_col``) and distances look round. The scale
``m_per_col`` is the smallest 1-2-5 value that fits every mark marked ``fit`` (vehicles and slots; trails
may run off the edge).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from swarm_follow.core import formations
from swarm_follow.core.rxstats import REBOOT_GAP, SeqStats, SlidingWindow

__all__ = [
    "REBOOT_GAP",
    "FormationSpec",
    "LinkLevel",
    "PlanMark",
    "PlanRaster",
    "RmsWindow",
    "SeqStats",
    "link_level",
    "nice_scale_m",
    "render_plan",
]

LinkLevel = Literal["ok", "amber", "red"]


def link_level(age_s: float, amber_after_s: float, stale_after_s: float) -> LinkLevel:
    """Health of a link from its heartbeat age: ``ok`` < ``amber_after_s`` ≤ ``amber`` < ``stale_after_s``."""
    if not age_s < stale_after_s:  # also inf (never heard) and NaN
        return "red"
    if age_s >= amber_after_s:
        return "amber"
    return "ok"


class RmsWindow(SlidingWindow[float]):
    """Root mean square of (time, value) samples over the last ``window_s``."""

    def __init__(self, window_s: float = 10.0) -> None:
        super().__init__(window_s)
        self._sum_sq = 0.0

    def add(self, time_s: float, value: float) -> None:
        """Add one sample (non-finite values are ignored)."""
        if math.isfinite(value):
            self._samples.append((time_s, value))
            self._sum_sq += value * value

    def _forget(self, value: float) -> None:
        self._sum_sq -= value * value

    def _prune(self, now_s: float) -> None:
        super()._prune(now_s)
        if not self._samples:
            self._sum_sq = 0.0  # no rounding residue once empty

    def count(self, now_s: float) -> int:
        """Samples in the window."""
        self._prune(now_s)
        return len(self._samples)

    def rms(self, now_s: float) -> float | None:
        """``sqrt(mean(value²))`` over the window, ``None`` when it is empty."""
        self._prune(now_s)
        if not self._samples:
            return None
        return math.sqrt(max(self._sum_sq, 0.0) / len(self._samples))


@dataclass(frozen=True)
class FormationSpec:
    """The formation the swarm flies, as the ground station needs it to draw slots and measure errors."""

    name: str = "linear"
    spacing_m: float = 50.0
    n_uavs: int = 2
    """Formation size, master included."""

    def __post_init__(self) -> None:
        formations.check_formation_name(self.name)
        if not (math.isfinite(self.spacing_m) and self.spacing_m > 0):
            raise ValueError(f"formation spacing must be a positive number of metres, got {self.spacing_m!r}")
        if self.n_uavs < 2:
            raise ValueError(f"a formation needs at least 2 UAVs, got {self.n_uavs}")

    def offsets_body_m(self) -> list[tuple[float, float]]:
        """(right_m, forward_m) of every slot relative to the master's slot."""
        formation = formations.get_formation(self.name)
        offsets = formation.body_offsets(self.n_uavs, self.spacing_m)
        master = offsets[formation.master_slot(self.n_uavs)]
        return [(float(r - master[0]), float(f - master[1])) for r, f in offsets]

    def master_slot(self) -> int:
        """Index of the master's own slot."""
        return formations.get_formation(self.name).master_slot(self.n_uavs)

    def slot_ned_m(
        self, slot_index: int, master_north_m: float, master_east_m: float, master_heading_rad: float
    ) -> tuple[float, float]:
        """(north_m, east_m) of slot ``slot_index`` for the master at a position and compass heading."""
        offsets = self.offsets_body_m()
        if not 0 <= slot_index < len(offsets):
            raise ValueError(f"slot {slot_index} is outside the formation's 0..{len(offsets) - 1}")
        right_m, forward_m = offsets[slot_index]
        d_north_m, d_east_m = formations.body_to_ned(right_m, forward_m, master_heading_rad)
        return master_north_m + float(d_north_m), master_east_m + float(d_east_m)


# ------------------------------------------------------------------------------------------------ plan view
@dataclass(frozen=True)
class PlanMark:
    """One character to draw at a horizontal position; later marks overwrite earlier ones in a cell."""

    north_m: float
    east_m: float
    char: str
    style: str = ""
    fit: bool = True
    """Whether the scale must keep this mark in view (trails do not: they may run off the edge)."""


@dataclass(frozen=True)
class PlanRaster:
    """A rasterised plan: ``cells[row][col]`` is a (char, style) pair; row 0 is the northmost."""

    cells: list[list[tuple[str, str]]]
    m_per_col: float
    """Metres east per character column."""
    m_per_row: float
    """Metres north per character row (twice ``m_per_col``: terminal cells are tall)."""
    centre_north_m: float
    centre_east_m: float

    def find(self, char: str) -> list[tuple[int, int]]:
        """(row, col) of every cell showing ``char``."""
        return [(r, c) for r, row in enumerate(self.cells) for c, (ch, _) in enumerate(row) if ch == char]


def nice_scale_m(minimum_m: float) -> float:
    """The smallest value of the 1-2-5 series (…, 0.5, 1, 2, 5, 10, …) that is ≥ ``minimum_m``."""
    if not (math.isfinite(minimum_m) and minimum_m > 0):
        return 1.0
    exponent = math.floor(math.log10(minimum_m))
    for mantissa in (1.0, 2.0, 5.0, 10.0):
        value = mantissa * 10.0**exponent
        if value >= minimum_m * (1 - 1e-12):
            return value
    return 10.0 ** (exponent + 1)  # pragma: no cover - the loop always returns


def render_plan(
    marks: list[PlanMark],
    width: int,
    height: int,
    *,
    centre_north_m: float = 0.0,
    centre_east_m: float = 0.0,
    min_m_per_col: float = 0.5,
) -> PlanRaster:
    """Rasterise ``marks`` on a ``width × height`` grid centred on the given point (see module docstring)."""
    if width < 3 or height < 3:
        raise ValueError(f"plan view needs at least 3×3 cells, got {width}×{height}")
    half_cols = (width - 1) / 2.0
    half_rows = (height - 1) / 2.0
    need = min_m_per_col
    for mark in marks:
        if mark.fit and math.isfinite(mark.north_m) and math.isfinite(mark.east_m):
            need = max(
                need,
                abs(mark.east_m - centre_east_m) / half_cols,
                abs(mark.north_m - centre_north_m) / (2.0 * half_rows),
            )
    m_per_col = nice_scale_m(need)
    m_per_row = 2.0 * m_per_col
    cells = [[(" ", "") for _ in range(width)] for _ in range(height)]
    centre_col, centre_row = round(half_cols), round(half_rows)
    for mark in marks:
        if not (math.isfinite(mark.north_m) and math.isfinite(mark.east_m)):
            continue
        col = centre_col + round((mark.east_m - centre_east_m) / m_per_col)
        row = centre_row - round((mark.north_m - centre_north_m) / m_per_row)
        if 0 <= row < height and 0 <= col < width:
            cells[row][col] = (mark.char[:1] or " ", mark.style)
    return PlanRaster(cells, m_per_col, m_per_row, centre_north_m, centre_east_m)
