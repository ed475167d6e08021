"""KML export: valid XML, one LineString placemark per track, coordinates within the run's bounds."""

from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from swarm_follow import runlog
from swarm_follow.report import kml
from tests.report.report_run import FOLLOWERS, HOME_ALT_M, SPACING_M, TAKEOFF_ALT_M, short_run_dir

NS = {"k": kml.KML_NS}


def _placemarks(path: Path) -> dict[str, tuple[str, np.ndarray]]:
    """name -> (altitudeMode, (K, 3) lon/lat/alt) of every placemark; fails on invalid XML."""
    root = ET.parse(path).getroot()
    assert root.tag == f"{{{kml.KML_NS}}}kml"
    out = {}
    for pm in root.iterfind(".//k:Placemark", NS):
        name = pm.findtext("k:name", namespaces=NS)
        lines = pm.findall("k:LineString", NS)
        assert len(lines) == 1, f"{name}: one LineString per placemark"
        mode = lines[0].findtext("k:altitudeMode", namespaces=NS)
        text = lines[0].findtext("k:coordinates", namespaces=NS)
        assert name is not None and mode is not None and text is not None
        coords = np.array([[float(v) for v in c.split(",")] for c in text.split()])
        out[name] = (mode, coords)
    return out


@pytest.fixture(scope="module")
def run_dir() -> Path:
    return short_run_dir()


def _bounds(run_dir: Path) -> tuple[float, float, float, float, float]:
    frames = [pd.read_csv(run_dir / runlog.MASTER_LOG)]
    frames += [pd.read_csv(p) for p in run_dir.glob("follower_*.csv")]
    all_rows = pd.concat(frames)
    return (
        all_rows["lat_deg"].min(),
        all_rows["lat_deg"].max(),
        all_rows["lon_deg"].min(),
        all_rows["lon_deg"].max(),
        all_rows["alt_rel_m"].max(),
    )


def test_one_track_per_vehicle_and_slot_within_the_run(run_dir: Path, tmp_path: Path) -> None:
    path = kml.run_kml(run_dir, tmp_path / "tracks.kml")
    marks = _placemarks(path)
    followers = sorted(p.stem.removeprefix("follower_") for p in run_dir.glob("follower_*.csv"))
    assert len(followers) == FOLLOWERS
    assert set(marks) == {"master"} | {f"follower {f}" for f in followers} | {
        f"slot {f} (ideal)" for f in followers
    }
    lat_min, lat_max, lon_min, lon_max, alt_max = _bounds(run_dir)
    eps_deg = 2.0 / 111_000.0  # the ideal slot may lie a little outside the flown tracks
    for name, (mode, c) in marks.items():
        assert mode == "absolute", name  # the run's settings record the home altitude
        lon, lat, alt = c[:, 0], c[:, 1], c[:, 2]
        assert lat.min() >= lat_min - eps_deg and lat.max() <= lat_max + eps_deg, name
        assert lon.min() >= lon_min - eps_deg and lon.max() <= lon_max + eps_deg, name
        # absolute altitude = home altitude (m AMSL) + altitude above home
        assert alt.min() >= HOME_ALT_M - 0.5 and alt.max() <= HOME_ALT_M + alt_max + 0.5, name
        assert alt.max() == pytest.approx(HOME_ALT_M + TAKEOFF_ALT_M, abs=1.0), name
    master = pd.read_csv(run_dir / runlog.MASTER_LOG)
    assert len(marks["master"][1]) == master["lat_deg"].notna().sum()
    assert np.allclose(marks["master"][1][:, 1], master["lat_deg"].dropna(), atol=1e-7)
    # the ideal slot is SPACING_M west of the master (heading north, linear formation)
    f = followers[0]
    slot_end, master_end = marks[f"slot {f} (ideal)"][1][-1], marks["master"][1][-1]
    east_m = (slot_end[0] - master_end[0]) * 111_320.0 * np.cos(np.radians(master_end[1]))
    assert east_m == pytest.approx(-SPACING_M, abs=1.0)


def test_without_slots_and_without_home_altitude(run_dir: Path, tmp_path: Path) -> None:
    bare = tmp_path / "bare"
    shutil.copytree(run_dir, bare)
    (bare / runlog.SUMMARY_JSON).unlink()  # no settings: home altitude unknown
    path = kml.run_kml(bare, include_slots=False)
    assert path == bare / "tracks.kml"
    marks = _placemarks(path)
    assert len(marks) == 1 + FOLLOWERS
    for mode, c in marks.values():
        assert mode == "relativeToGround"
        assert c[:, 2].max() == pytest.approx(TAKEOFF_ALT_M, abs=1.0)
    explicit = _placemarks(kml.run_kml(bare, tmp_path / "x.kml", home_alt_m=50.0))
    assert all(mode == "absolute" and c[:, 2].min() >= 49.5 for mode, c in explicit.values())


def test_build_kml_skips_non_finite_rows_and_empty_tracks(tmp_path: Path) -> None:
    a = kml.Track(
        "a", np.array([39.0, np.nan, 39.1]), np.array([-0.3, -0.3, -0.31]), np.array([10.0, 11.0, 12.0])
    )
    empty = kml.Track("b", np.array([np.nan]), np.array([0.0]), np.array([0.0]))
    path = kml.write_kml(tmp_path / "t.kml", [a, empty], altitude_mode="relativeToGround")
    assert path.read_text(encoding="utf-8").startswith("<?xml")
    marks = _placemarks(path)
    assert list(marks) == ["a"]
    assert marks["a"][1].tolist() == [[-0.3, 39.0, 10.0], [-0.31, 39.1, 12.0]]
    with pytest.raises(kml.KmlError, match="altitude_mode"):
        kml.build_kml([a], altitude_mode="sea")
    with pytest.raises(kml.KmlError, match="same length"):
        kml.Track("c", np.zeros(2), np.zeros(3), np.zeros(2)).coordinates()
    with pytest.raises(ValueError, match="no such directory"):
        kml.run_kml(tmp_path / "nope")
