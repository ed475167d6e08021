"""KML export of a run's tracks for Google Earth (the tool the thesis used to look at its flights).

One ``<Placemark>`` with a ``<LineString>`` per track: the master, each follower and, optionally, each
follower's *ideal slot track* (where the follower should have been: the master's true position plus the
formation offset rotated by the master's true heading, :mod:`swarm_follow.core.metrics`). Written with
``xml.etree`` (no dependency), KML 2.2 namespace.

Altitude
--------
The logs hold ``alt_rel_m`` (metres above home). With the home's altitude above mean sea level known
(``home_alt_m``, e.g. from the run's settings) coordinates are written ``absolute`` as
``home_alt_m + alt_rel_m``; otherwise ``relativeToGround`` with ``alt_rel_m`` (exact over flat ground at
the home's height). Coordinates are ``lon,lat,alt`` in degrees and metres, as KML requires; rows with a
non-finite coordinate are skipped.

:func:`build_kml` and :func:`write_kml` take plain :class:`Track` lists; :func:`run_kml` builds the tracks
of a run folder (via :func:`swarm_follow.report.data.prepare_run`) and writes ``tracks.kml``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from swarm_follow.report.data import RunData, float_col, prepare_run

KML_NS = "http://www.opengis.net/kml/2.2"
ALTITUDE_MODES = ("absolute", "relativeToGround", "clampToGround")

_PALETTE = ("ff1f77b4", "ff0e7fff", "ff2ca02c", "ff2827d6", "ffbd6794", "ff4b568c", "ffc277e3", "ffcfbe17")
"""KML colours are aabbggrr: matplotlib's tab10 cycle (skipping black, kept for the master)."""


class KmlError(ValueError):
    """Bad input to the KML writer."""


@dataclass(frozen=True)
class Track:
    """A named 3-D track: degrees and metres (``alt_m`` as the altitude mode says)."""

    name: str
    lat_deg: npt.NDArray[np.float64]
    lon_deg: npt.NDArray[np.float64]
    alt_m: npt.NDArray[np.float64]
    color_abgr: str = "ff000000"
    """KML colour ``aabbggrr``."""
    width_px: float = 2.0
    description: str = ""
    dashed: bool = False
    """Rendered thinner and half transparent (KML has no dash style): for ideal slot tracks."""

    def coordinates(self) -> str:
        """``lon,lat,alt`` tuples separated by spaces, finite rows only (7 decimals ≈ 1 cm)."""
        lat = np.asarray(self.lat_deg, dtype=float)
        lon = np.asarray(self.lon_deg, dtype=float)
        alt = np.asarray(self.alt_m, dtype=float)
        if not lat.shape == lon.shape == alt.shape:
            raise KmlError(f"track {self.name!r}: lat, lon and alt must have the same length")
        ok = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt)
        return " ".join(f"{x:.7f},{y:.7f},{z:.2f}" for x, y, z in zip(lon[ok], lat[ok], alt[ok], strict=True))


def palette_color(index: int) -> str:
    """The ``index``-th colour of the follower palette (KML ``aabbggrr``)."""
    return _PALETTE[index % len(_PALETTE)]


def _sub(parent: ET.Element, tag: str, text: str | None = None) -> ET.Element:
    el = ET.SubElement(parent, f"{{{KML_NS}}}{tag}")
    if text is not None:
        el.text = text
    return el


def build_kml(
    tracks: Sequence[Track], *, name: str = "swarm-follow run", altitude_mode: str = "absolute"
) -> ET.ElementTree:
    """A KML document with one style and one LineString placemark per track (tracks with no finite point
    are left out). Raises :class:`KmlError` for an unknown altitude mode."""
    if altitude_mode not in ALTITUDE_MODES:
        raise KmlError(f"altitude_mode must be one of {', '.join(ALTITUDE_MODES)}, got {altitude_mode!r}")
    ET.register_namespace("", KML_NS)
    root = ET.Element(f"{{{KML_NS}}}kml")
    doc = _sub(root, "Document")
    _sub(doc, "name", name)
    for i, track in enumerate(tracks):
        coords = track.coordinates()
        if not coords:
            continue
        style_id = f"style{i}"
        style = _sub(doc, "Style")
        style.set("id", style_id)
        line_style = _sub(style, "LineStyle")
        color = track.color_abgr
        if track.dashed:
            color = "80" + color[2:]
        _sub(line_style, "color", color)
        _sub(line_style, "width", f"{track.width_px * (0.5 if track.dashed else 1.0):g}")
        placemark = _sub(doc, "Placemark")
        _sub(placemark, "name", track.name)
        if track.description:
            _sub(placemark, "description", track.description)
        _sub(placemark, "styleUrl", f"#{style_id}")
        line = _sub(placemark, "LineString")
        _sub(line, "tessellate", "1")
        _sub(line, "altitudeMode", altitude_mode)
        _sub(line, "coordinates", coords)
    tree = ET.ElementTree(root)
    ET.indent(tree, space=" ")
    return tree


def write_kml(
    path: str | Path,
    tracks: Sequence[Track],
    *,
    name: str = "swarm-follow run",
    altitude_mode: str = "absolute",
) -> Path:
    """Write :func:`build_kml` to ``path`` (UTF-8, XML declaration); returns the path."""
    p = Path(path)
    build_kml(tracks, name=name, altitude_mode=altitude_mode).write(p, encoding="utf-8", xml_declaration=True)
    return p


def write_run_kml(
    data: RunData, path: str | Path, *, include_slots: bool = True, home_alt_m: float | None = None
) -> Path:
    """The run's tracks as KML (the module docstring gives the altitude rule)."""
    home_alt = home_alt_m if home_alt_m is not None else data.home_alt_m
    mode = "absolute" if home_alt is not None else "relativeToGround"
    base = home_alt if home_alt is not None else 0.0
    m = data.master
    tracks = [
        Track(
            name="master",
            lat_deg=float_col(m, "lat_deg"),
            lon_deg=float_col(m, "lon_deg"),
            alt_m=base + float_col(m, "alt_rel_m"),
            color_abgr="ff000000",
            width_px=3.0,
        )
    ]
    for i, (name, f) in enumerate(data.followers.items()):
        color = palette_color(i)
        tracks.append(
            Track(
                name=f"follower {name}",
                lat_deg=f.column("lat_deg"),
                lon_deg=f.column("lon_deg"),
                alt_m=base + f.column("alt_rel_m"),
                color_abgr=color,
            )
        )
        if include_slots and len(f.slot_ned_m):
            s = f.slot_ned_m
            s = s[np.isfinite(s).all(axis=1)]  # no ideal slot where the master's truth log has ended
        if include_slots and len(f.slot_ned_m) and len(s):
            lat, lon, _ = data.frame.to_geodetic(s[:, 0], s[:, 1], np.zeros(len(s)))
            tracks.append(
                Track(
                    name=f"slot {name} (ideal)",
                    lat_deg=np.asarray(lat, dtype=float),
                    lon_deg=np.asarray(lon, dtype=float),
                    alt_m=base - s[:, 2],
                    color_abgr=color,
                    dashed=True,
                    description="where the follower should have been: master truth + rotated offset",
                )
            )
    return write_kml(path, tracks, name=f"swarm-follow {data.directory.name}", altitude_mode=mode)


def run_kml(
    run_dir: str | Path,
    path: str | Path | None = None,
    *,
    include_slots: bool = True,
    home_alt_m: float | None = None,
) -> Path:
    """``tracks.kml`` (or ``path``) of a run folder: master, followers and (``include_slots``) their ideal
    slot tracks. ``home_alt_m`` (m AMSL) defaults to the run settings' home altitude when recorded; without
    it the file uses ``relativeToGround``. Raises ValueError (one line) for a folder that is not a run."""
    data = prepare_run(run_dir)
    target = Path(path) if path is not None else data.directory / "tracks.kml"
    return write_run_kml(data, target, include_slots=include_slots, home_alt_m=home_alt_m)
