"""One flight's analysis (overshoot, slot motion), and one real tiny flight through run_bench (and its resume)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from swarm_follow import bench
from tests.helpers import Keyframe, write_velocity_mission

# ----------------------------------------------------------------------------------------------- analysis


def test_analyse_flight_overshoot_and_slot_motion() -> None:
    t = np.arange(0.0, 20.0, 0.1)
    master = pd.DataFrame(
        {
            "t_s": t,
            "phase": ["mission"] * t.size,
            "north_m": 5.0 * t,
            "east_m": 0.0,
            "down_m": -20.0,
            "vel_n_m_s": 5.0,
            "vel_e_m_s": 0.0,
            "heading_rad": 0.0,
            "heading_rate_rad_s": 0.0,
        }
    )
    ahead = 2.0 * np.sin(
        np.pi * t / 20.0
    )  # the follower runs up to 2 m ahead of its slot (50 m to the right)
    follower = pd.DataFrame(
        {
            "t_s": t,
            "north_m": 5.0 * t + ahead,
            "east_m": 50.0,
            "down_m": -20.0,
            "offset_right_m": 50.0,
            "offset_forward_m": 0.0,
            "offset_down_m": 0.0,
        }
    )
    a = bench.analyse_flight(master, {"2": follower})["2"]
    assert a.overshoot_m == pytest.approx(2.0, abs=1e-3)
    assert a.slot_speed_max_m_s == pytest.approx(5.0)
    assert a.slot_accel_max_m_s2 == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(a.error_m, np.abs(ahead), atol=1e-9)
    # rotating at 0.3 rad/s about a hovering master: slot speed ψ̇·r = 15 m/s, centripetal ψ̇²·r = 4.5 m/s²
    master["north_m"] = 0.0
    master["vel_n_m_s"] = 0.0
    master["heading_rad"] = (0.3 * t + np.pi) % (2 * np.pi) - np.pi
    master["heading_rate_rad_s"] = 0.3
    a = bench.analyse_flight(master, {"2": follower})["2"]
    assert a.slot_speed_max_m_s == pytest.approx(15.0)
    assert a.slot_accel_max_m_s2 == pytest.approx(4.5, rel=0.01)
    assert a.time_above_speed_limit_s == pytest.approx(19.9, abs=0.11)


# ----------------------------------------------------------------------------------------------- a real flight

SHORT_TRACK: list[Keyframe] = [(0, 0, 0), (1, 4, 0), (6, 4, 0), (7, 0, 4), (10, 0, 4)]
"""A 10 s test track: north at 4 m/s, then east."""


def test_run_bench_flies_a_tiny_virtual_flight(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    track = tmp_path / "short.csv"
    write_velocity_mission(track, SHORT_TRACK)
    out = tmp_path / "bench"
    code = bench.run_bench(
        controllers=["ffpid"],
        estimators=["kalman"],
        missions=[str(track)],
        periods_s=[0.1],
        losses=[0.0],
        latencies_s=[0.0],
        jitters_s=[],
        followers=1,
        quick=True,
        out_dir=out,
        workers=1,
    )
    assert code == 0
    flights = pd.read_csv(out / bench.FLIGHTS_CSV)
    assert len(flights) == 1
    r = flights.iloc[0]
    assert r["status"] == "ok" and r["controller"] == "ffpid" and r["mission"] == "short"
    assert 0.0 < r["rms_error_m"] <= r["max_error_m"] < 10.0
    assert r["commands_sent"] > 50 and 40.0 < r["min_separation_m"] < 60.0
    assert r["sim_time_s"] > 20.0 and r["speed_factor"] > 1.0
    assert 0.0 < r["reference_us"] < 10_000.0  # the machine timed as the flight ended
    # the master's 4 m/s, plus ω × r of any heading rate at corners (≤ 0.07 rad/s) at the 50 m lever
    assert 3.7 < r["slot_speed_max_m_s"] < 4.0 + 50.0 * 0.07
    md = (out / bench.REPORT_MD).read_text()
    assert f"{r['rms_error_m']:.2f}" in md
    errors = pd.read_csv(out / bench.ERRORS_CSV)
    assert len(errors) > 50 and errors["error_m"].max() == pytest.approx(r["max_error_m"], abs=0.01)
    assert (out / "error_vs_time_p0.1.png").stat().st_size > 1000
    data = pd.read_csv(out / "error_vs_time_p0.1.csv")
    assert set(data["flight_id"]) == {r["flight_id"]}
    printed = capsys.readouterr().out
    assert "Targets:" in printed and "rms_0.1s" in printed


def test_resume_keeps_earlier_flights_and_flies_only_the_rest(tmp_path: Path) -> None:
    track = tmp_path / "short.csv"
    write_velocity_mission(track, SHORT_TRACK)
    kwargs: dict[str, Any] = {
        "controllers": ["ffpid"],
        "estimators": ["kalman"],
        "missions": [str(track)],
        "periods_s": [0.1],
        "losses": [0.0],
        "latencies_s": [0.0],
        "jitters_s": [],
        "quick": True,
        "workers": 1,
        "out_dir": tmp_path / "bench",
    }
    (spec,) = bench.build_matrix(**{k: v for k, v in kwargs.items() if k not in ("workers", "out_dir")})
    earlier = bench.empty_outcome(spec, "ok", "")
    earlier.row.update(
        rms_error_m=0.123, max_error_m=0.5, speed_factor=50.0, wall_time_s=1.0, sim_time_s=50.0
    )
    t = np.linspace(0.0, 10.0, 11)
    earlier.series = {"2": (t, np.full(t.size, 0.123))}
    earlier.follower_rows = [{"flight_id": spec.flight_id, "follower": "2", "rms_error_m": 0.123}]
    bench.write_results([earlier], tmp_path / "bench")
    assert bench.run_bench(resume=True, **kwargs) == 0
    flights = pd.read_csv(tmp_path / "bench" / bench.FLIGHTS_CSV)
    assert list(flights["rms_error_m"]) == [0.123]  # kept, not flown again
    assert "0.12" in (tmp_path / "bench" / bench.REPORT_MD).read_text()
    restored = bench.load_outcomes(tmp_path / "bench")
    np.testing.assert_allclose(restored[0].series["2"][1], 0.123)
