"""``python -m swarm_follow.sitl.characterize``: the step-response numbers behind sitl/README.md's table."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from swarm_follow.sitl.characterize import analyse_corner, attitude_rows_from_tlog, main


def test_characterize_embedded_prints_the_sitl_like_step(capsys: pytest.CaptureFixture[str]) -> None:
    """On the embedded simulator a 1 m/s step fits SITL's measured τ 0.43 s / θ 0.24 s / K 0.98 (speedup 1)."""
    assert main(["--speeds", "1"]) == 0
    line = capsys.readouterr().out.strip()
    m = re.search(r"tau ([\d.]+) s, theta ([\d.]+) s, K ([\d.]+);.*stopped ([\d.]+) s", line)
    assert m is not None, line
    tau_s, theta_s, gain, stop_s = (float(x) for x in m.groups())
    assert tau_s == pytest.approx(0.43, abs=0.05)
    assert theta_s == pytest.approx(0.24, abs=0.05)
    assert gain == pytest.approx(1.0, abs=0.05)
    assert stop_s == pytest.approx(3.95, abs=0.3)  # GUID_TIMEOUT 3 s, then braking (SITL 3.95 s)


def test_characterize_modes_land_like_sitl(capsys: pytest.CaptureFixture[str]) -> None:
    """LAND from 20 m as SITL V4.7.0-dev measured it: below 10 m after 8.4–8.5 s (the descent slows into
    LAND_ALT_LOW), touchdown 28.0 s, disarmed 30.6–31.3 s; RTL disarms (its return is quicker than SITL's)."""
    assert main(["--speeds", "1", "--modes"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    m = re.search(r"below 10 m after ([\d.]+) s, touchdown ([\d.]+) s, disarmed ([\d.]+) s; RTL", line)
    assert m is not None, line
    below_10_m_s, touchdown_s, disarmed_s = (float(x) for x in m.groups())
    assert below_10_m_s == pytest.approx(8.45, abs=0.5)
    assert touchdown_s == pytest.approx(28.0, abs=1.0)
    assert disarmed_s == pytest.approx(31.0, abs=1.2)
    assert re.search(r"RTL from [\d.]+ m: home [\d.]+ s, disarmed [\d.]+ s", line), line


def test_characterize_corner_measures_the_heading_wobble_and_keeps_a_small_tlog(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """SITL V4.7.0-dev at this corner: heading wobble ±1–2°, |yawspeed − ψ̇| up to 0.11 rad/s, the Euler
    rate within 0.026 rad/s (RMS 0.002)."""
    tlog_path = tmp_path / "corner.tlog"
    assert main(["--speeds", "1", "--hold", "1", "--corner", "--tlog", str(tlog_path)]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    m = re.search(
        r"heading wobble ([\d.]+) deg .*\|yawspeed - heading rate\| up to ([\d.]+) rad/s, Euler rate within "
        r"([\d.]+) \(RMS ([\d.]+)\)",
        line,
    )
    assert m is not None, line
    wobble_deg, yawspeed_error, euler_error, euler_rms = (float(x) for x in m.groups())
    assert 1.5 < wobble_deg < 4.0
    assert 0.08 < yawspeed_error < 0.16
    assert euler_error < 0.03 and euler_rms < 0.005
    assert 5_000 < tlog_path.stat().st_size < 50_000
    assert analyse_corner(attitude_rows_from_tlog(tlog_path)).yawspeed_error_max_rad_s == pytest.approx(
        yawspeed_error, abs=1e-3
    )


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--speeds", "1,x"], "could not convert"),
        (["--speeds", "-1"], "must be positive"),
        (["--connect", "tcp:nope"], "bad connection string"),
    ],
)
def test_characterize_bad_input_is_one_line(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err
