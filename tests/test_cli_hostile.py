"""Issue 16's careless-user rows, each through the real command line: one error line, exit code 2, nothing
started; the failsafes that hold whatever the configuration (rows 4, 5, 6, 8, 9)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm_follow.cli import main
from swarm_follow.cli.checks import read_key_file
from swarm_follow.core.wire import KeyFileError
from swarm_follow.runner import EXIT_TIME_LIMIT, RunSettings, fly_virtual
from tests.helpers import free_base_port, free_udp_port

FOLLOWER = ["node", "follower", "--connect", "tcp:127.0.0.1:5760", "--slot", "0", "--uavs", "2"]
MASTER = ["node", "master", "--connect", "tcp:127.0.0.1:5760"]


def one_error_line(capsys: pytest.CaptureFixture[str], argv: list[str], *needles: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("swarm-follow: error: "), err
    for needle in needles:
        assert needle in err[0], err[0]
    return err[0]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["run", "--virtual", "--period", "1e9"], "--period must be between"),  # row 4
        (["run", "--virtual", "--period", "1e-6"], "--period must be between"),  # row 9: hung
        (["run", "--virtual", "--master-timeout", "1e9"], "--master-timeout must be"),
        (["run", "--virtual", "--period", "1", "--master-timeout", "0.5"], "lost between two"),
        (["run", "--virtual", "--backend", "ardupilot"], "--virtual flies the embedded"),
        (["run", "--virtual", "--gcs"], "--gcs"),
        (["run", "--virtual", "--fence-radius", "20"], "--fence-radius 20 m does not hold"),
        (["run", "--virtual", "--altitude-floor", "30"], "--altitude-floor 30 m is above"),
        (["run", "--virtual", "--min-separation", "60"], "--min-separation 60 m is not below"),
        (["run", "--virtual", "--altitude-floor", "2", "--fence-max-alt", "15"], "--fence-max-alt 15 m"),
        ([*FOLLOWER[:-1], "100000"], "--uavs must be between 2 and 255"),
        ([*FOLLOWER, "--master-sysid", "0"], "--master-sysid must be"),
        ([*FOLLOWER, "--master-sysid", "999"], "--master-sysid must be"),
        ([*FOLLOWER, "--control-rate", "1e9"], "--control-rate must be between"),
        ([*FOLLOWER, "--fence-radius", "30"], "--fence-radius 30 m"),
        ([*FOLLOWER, "--period", "1e9"], "--period"),
        ([*MASTER, "--period", "1e9"], "--period"),
    ],
)
def test_option_combinations_that_cannot_work_are_refused(
    capsys: pytest.CaptureFixture[str], argv: list[str], needle: str
) -> None:
    one_error_line(capsys, argv, needle)


def test_bad_key_files_are_one_line_errors(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    big = tmp_path / "big.key"
    big.write_text("ab" * 4000)
    for key in (fifo, Path("/dev/zero"), big, tmp_path):
        one_error_line(capsys, [*FOLLOWER, "--key-file", str(key)], "key file")


def test_a_key_file_is_read_only_if_it_is_a_small_regular_file(tmp_path: Path) -> None:
    """Row 8 of issue 16: a FIFO hung the node, /dev/zero gave MemoryError; over 4 KiB is refused."""
    key = bytes(range(32))
    hex_file = tmp_path / "key.hex"
    hex_file.write_text(key.hex()[:32] + "\n  " + key.hex()[32:] + "\n")
    assert read_key_file(hex_file) == key
    assert read_key_file(str(hex_file)) == key
    raw_file = tmp_path / "key.bin"
    raw_file.write_bytes(b"\xff\x00 not hex at all \x01\x02")
    assert read_key_file(raw_file) == b"\xff\x00 not hex at all \x01\x02"
    with pytest.raises(KeyFileError, match="cannot read"):
        read_key_file(tmp_path / "missing")
    short = tmp_path / "short"
    short.write_text("00" * 15)
    with pytest.raises(KeyFileError, match=r"key file '.*short' holds a 15-byte hex key"):
        read_key_file(short)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for path in (tmp_path, fifo, Path("/dev/zero")):  # a directory, what would block, what never ends
        with pytest.raises(KeyFileError, match="not a regular file"):
            read_key_file(path)
    big = tmp_path / "big"
    big.write_text("ab" * 2049)
    with pytest.raises(KeyFileError, match="4098 bytes; at most 4096"):
        read_key_file(big)
    big.write_text("ab" * 2048)
    assert len(read_key_file(big)) == 2048


def test_field_nodes_refuse_to_start_unauthenticated_off_loopback(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """Row 3: no key means anyone on the LAN flies the swarm; on loopback (simulation) it is allowed, said."""
    lan = ["--broadcast", "192.168.77.255:14650"]
    for node in (FOLLOWER, MASTER):
        one_error_line(capsys, [*node, *lan], "--insecure", "--key-file")
    # With --insecure (or a key) it goes on: to the connection, which fails in one line too.
    nothing = ["--connect", "serial:/nonexistent"]
    assert main([*FOLLOWER[:2], *nothing, *FOLLOWER[4:], *lan, "--insecure"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "WARNING: unauthenticated broadcasts on 192.168.77.255:14650 (--insecure)" in err[0]
    assert len(err) == 2 and err[1].startswith("swarm-follow: error: --connect serial:/nonexistent"), err


def test_connection_failures_are_one_line_errors(tmp_path: Path) -> None:
    """Row 8: a tcp: port with nothing listening, a missing serial device, an unresolvable host."""
    connects = ("serial:/nonexistent", "tcp:no-such-host.invalid:5760", "tcp:127.0.0.1:1")
    argvs = [
        [sys.executable, "-m", "swarm_follow", *FOLLOWER[:2], "--connect", c, *FOLLOWER[4:]] for c in connects
    ]
    procs = [  # side by side: each waits out its own connection timeout
        subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
        for argv in argvs
    ]
    try:
        outcomes = [(proc.communicate(timeout=60)[1], proc.returncode) for proc in procs]
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    for connect, (stderr, returncode) in zip(connects, outcomes, strict=True):
        assert returncode == 2, stderr
        errors = [line for line in stderr.splitlines() if "error" in line.lower()]
        assert len(errors) == 1 and "Traceback" not in stderr, stderr
        assert connect in errors[0]


def test_a_vehicle_that_refuses_the_node_mid_start_is_one_error_line_not_a_traceback(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """An autopilot that refuses GUIDED from a GCS (FLTMODE_GCSBLOCK bit 4): the scripted master cannot take
    off. Its node ends with exit code 1 and one line saying why, where it printed a traceback."""
    port = free_base_port(1)
    sim = subprocess.Popen([sys.executable, "-m", "swarm_follow", "sim", "--base-port", str(port),
                            "--ready-delay", "0", "--param", "FLTMODE_GCSBLOCK=16"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        code = main([*MASTER[:2], "--connect", f"tcp:127.0.0.1:{port}", "--broadcast",
                     f"127.255.255.255:{free_udp_port()}", "--mission", "square"])  # fmt: skip
    finally:
        sim.send_signal(signal.SIGINT)
        sim.communicate(timeout=30)
    err = capsys.readouterr().err
    assert code == 1, err
    assert "Traceback" not in err, err
    errors = [line for line in err.splitlines() if "error" in line.lower()]
    assert len(errors) == 1 and errors[0].startswith("swarm-follow: error: master: "), err
    assert "GUIDED" in errors[0] and "GCS entry disabled (FLTMODE_GCSBLOCK)" in errors[0], errors[0]


def test_an_unwritable_log_folder_is_refused_before_flying(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """Row 6: an existing file or a read-only folder as --log-dir gave a traceback after the whole flight."""
    a_file = tmp_path / "some_file"
    a_file.write_text("")
    start = time.monotonic()
    one_error_line(capsys, ["run", "--virtual", "--log-dir", str(a_file)], "existing file")
    assert time.monotonic() - start < 10.0  # refused, not flown
    one_error_line(capsys, [*FOLLOWER, "--log-dir", str(a_file)], "existing file")
    read_only = tmp_path / "ro"
    read_only.mkdir()
    read_only.chmod(0o500)
    try:
        if os.access(read_only, os.W_OK):
            pytest.skip("running as root: a read-only folder is writable")
        one_error_line(capsys, ["run", "--virtual", "--log-dir", str(read_only / "runs")], "not writable")
        one_error_line(capsys, [*FOLLOWER, "--log-dir", str(read_only)], "not writable")
    finally:
        read_only.chmod(0o700)


def test_missions_too_big_or_too_long_are_refused(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """Row 8: time_s 1e9, 2 M rows, a 50 MB CSV field; row 5: a home-only .waypoints, a waypoint at 1e9 m."""
    header = "time_s,vel_n_m_s,vel_e_m_s,vel_d_m_s,yaw_deg\n"
    long = tmp_path / "long.csv"
    long.write_text(header + "0,0,0,0,0\n1e9,0,0,0,0\n")
    rows = tmp_path / "rows.csv"
    rows.write_text(header + "".join(f"{k / 100},0,0,0,0\n" for k in range(400_000)))
    field = tmp_path / "field.csv"
    field.write_text(header + '0,"' + "x" * 6_000_000 + '",0,0,0\n')
    wpl = "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t39.4825\t-0.3465\t10\t1\n"
    home_only = tmp_path / "home.waypoints"
    home_only.write_text(wpl)
    high = tmp_path / "high.waypoints"
    high.write_text(wpl + "1\t0\t3\t16\t0\t0\t0\t0\t39.4825\t-0.3465\t1e9\t1\n")
    for mission, needle in ((long, "time_s 1e+09"), (rows, "bytes"), (field, "bytes"), (home_only, "nothing"),
                            (high, "altitude")):  # fmt: skip
        one_error_line(capsys, ["run", "--virtual", "--mission", str(mission)], needle)
    assert rows.stat().st_size > 5_000_000
    fewer = tmp_path / "fewer.csv"
    fewer.write_text(header + "".join(f"{k / 100},0,0,0,0\n" for k in range(100_002)))
    one_error_line(capsys, ["run", "--virtual", "--mission", str(fewer)], "more than 100000 data rows")


def test_a_virtual_run_that_hits_its_time_limit_exits_non_zero(tmp_path: Path) -> None:
    """Row 5: ``fly_virtual(...).exit_codes`` was ``{}``, and the run exited 0."""
    result = fly_virtual(RunSettings(followers=1), max_sim_time_s=50.0)
    assert result.time_limit_s == 50.0
    assert result.exit_codes == {"master": EXIT_TIME_LIMIT, "2": EXIT_TIME_LIMIT}
    assert result.truth is not None and set(result.truth["sysid"]) == {1, 2}  # the world's record, 10 Hz
    assert len(result.truth) >= 2 * 500 and result.truth["t_s"].max() >= 49.9
    proc = subprocess.run([sys.executable, "-c", "import sys; from swarm_follow import runner; sys.exit("
                           "runner.run_virtual_swarm(runner.RunSettings(followers=1, log_root=sys.argv[1]), "
                           "max_sim_time_s=50.0))", str(tmp_path)], capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert proc.returncode == 1, proc.stderr
    assert "time limit of 50 s" in proc.stderr and "master, 2 still flying" in proc.stderr
    assert len(list(tmp_path.glob("*/follower_2.csv"))) == 1  # what was flown is written
    assert len(list(tmp_path.glob("*/truth.csv"))) == 1


def test_ctrl_c_in_a_virtual_run_writes_what_it_has_and_exits_130(tmp_path: Path) -> None:
    """Row 8: Ctrl-C in ``run --virtual`` left a 74-line traceback and no run folder."""
    proc = subprocess.Popen([sys.executable, "-m", "swarm_follow", "run", "--virtual", "--followers", "3",
                             "--log-dir", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob("*_virtual")) and time.monotonic() < deadline:  # folder made before flying
        time.sleep(0.2)
    time.sleep(1.0)  # into the flight (3 followers: 6 s on a fast 2-core machine, where 1 took 2.9 s)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines[-1].startswith("swarm-follow: interrupted after") and len(lines) <= 2, err
    (folder,) = tmp_path.glob("*_virtual")
    assert (folder / "master.csv").stat().st_size > 1000
    assert (folder / "follower_2.csv").exists() and (folder / "summary.json").exists()


def test_report_into_an_existing_file_is_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """Row 8: ``report --out existing_file`` gave a traceback."""
    a_file = tmp_path / "existing_file"
    a_file.write_text("")
    one_error_line(capsys, ["report", str(tmp_path), "--out", str(a_file)], "--out", "existing file")
