"""swarm_follow.sitl without flying: finding the binary and defaults, layout, argv, the CLI function's errors,
the FOLLOW baseline's parameters and relay encoding; and (marked ``sitl``, a few seconds each) the supervisor
on real SITL processes: listening ports, clean stop on SIGTERM, no orphan when the supervisor is killed."""

from __future__ import annotations

import io
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_follow.core import wire
from swarm_follow.nodes.ardupilot_follow import LeadRelay, follow_params
from swarm_follow.sim.world import SimConfig
from swarm_follow.sitl import (
    PROJECT_SITL_DIR,
    SitlConfigError,
    SitlNotFound,
    SitlOptions,
    SitlSwarm,
    SitlSwarmConfig,
    find_copter_defaults,
    find_sitl_binary,
    ground_homes,
    parse_param_file,
    run_sitl,
)
from swarm_follow.sitl.launcher import _listening_tcp_ports
from tests.conftest import free_sitl_base_port


def _fake_binary(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("#!/bin/sh\nexit 0\n")
    path.chmod(0o755)
    return path


@pytest.fixture
def no_sitl_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """No SITL anywhere: env vars unset, PATH an empty folder."""
    monkeypatch.delenv("SWARM_FOLLOW_SITL", raising=False)
    monkeypatch.delenv("ARDUPILOT_HOME", raising=False)
    empty = tmp_path / "empty_path"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    return empty


def test_find_binary_search_order(no_sitl_env: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    on_path = _fake_binary(no_sitl_env / "arducopter")
    assert find_sitl_binary() == on_path.resolve()
    tree = tmp_path / "ap"
    in_tree = _fake_binary(tree / "build/sitl/bin/arducopter")
    monkeypatch.setenv("ARDUPILOT_HOME", str(tree))
    assert find_sitl_binary() == in_tree.resolve()
    env_binary = _fake_binary(tmp_path / "env" / "arducopter")
    monkeypatch.setenv("SWARM_FOLLOW_SITL", str(env_binary))
    assert find_sitl_binary() == env_binary.resolve()
    explicit = _fake_binary(tmp_path / "explicit" / "my-copter")
    assert find_sitl_binary(explicit) == explicit.resolve()


def test_find_binary_errors_say_how_to_get_one(
    no_sitl_env: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with pytest.raises(SitlNotFound, match=r"not found.*ardupilot\.org.*--sitl-binary"):
        find_sitl_binary()
    not_executable = tmp_path / "arducopter"
    not_executable.write_text("")
    with pytest.raises(SitlNotFound, match="is not an executable file"):
        find_sitl_binary(not_executable)
    monkeypatch.setenv("SWARM_FOLLOW_SITL", str(tmp_path / "missing"))
    with pytest.raises(SitlNotFound, match="SWARM_FOLLOW_SITL="):
        find_sitl_binary()  # a wrong explicit setting never falls back silently to another binary


def test_defaults_are_copter_parm_then_project_files(
    no_sitl_env: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    tree = tmp_path / "ap"
    binary = _fake_binary(tree / "build/sitl/bin/arducopter")
    copter_parm = tree / "Tools/autotest/default_params/copter.parm"
    copter_parm.parent.mkdir(parents=True)
    copter_parm.write_text("FRAME_CLASS 1\n")
    defaults = find_copter_defaults(binary)
    assert defaults[0] == copter_parm
    assert PROJECT_SITL_DIR / "swarm.parm" in defaults[1:]
    monkeypatch.setattr("swarm_follow.sitl.launcher.DEFAULT_ARDUPILOT_ROOTS", ())
    assert find_copter_defaults(_fake_binary(tmp_path / "elsewhere/arducopter")) == sorted(
        PROJECT_SITL_DIR.glob("*.parm")
    )
    # installed outside a tree: PREFIX/bin/arducopter with PREFIX/share/ardupilot/copter.parm
    installed = _fake_binary(tmp_path / "prefix/bin/arducopter")
    assert find_copter_defaults(installed) == sorted(PROJECT_SITL_DIR.glob("*.parm"))  # no copter.parm yet
    installed_parm = tmp_path / "prefix/share/ardupilot/copter.parm"
    installed_parm.parent.mkdir(parents=True)
    installed_parm.write_text("FRAME_CLASS 1\n")
    assert find_copter_defaults(installed)[0] == installed_parm
    (tmp_path / "links/bin").mkdir(parents=True)
    (tmp_path / "links/bin/arducopter").symlink_to(installed)  # a link elsewhere: the link's target's prefix
    assert find_copter_defaults(tmp_path / "links/bin/arducopter")[0] == installed_parm


def test_project_param_file_and_parser(tmp_path: Path) -> None:
    params = parse_param_file(PROJECT_SITL_DIR / "swarm.parm")
    assert params["GUID_TIMEOUT"] == 3.0
    assert params["FENCE_ENABLE"] == 0.0
    bad = tmp_path / "bad.parm"
    bad.write_text("GOOD 1\nBROKEN\n")
    with pytest.raises(SitlConfigError, match=r"bad\.parm:2"):
        parse_param_file(bad)


@pytest.mark.parametrize(("layout", "heading_deg"), [("line", 0.0), ("line", 30.0), ("grid", 135.0)])
def test_ground_homes_match_the_embedded_layout(layout: str, heading_deg: float) -> None:
    sim = SimConfig(n_vehicles=5, home=(39.4825, -0.3465, 10.0, heading_deg), layout=layout, spacing_m=5.0)
    from swarm_follow.core.geo import LocalFrame

    frame = LocalFrame(*sim.home[:3])
    homes = ground_homes(sim.home, 5, 5.0, layout)
    for (lat_deg, lon_deg, alt_m, hdg_deg), (north_m, east_m) in zip(
        homes, sim.ground_offsets_m(), strict=True
    ):
        got_n, got_e, _ = frame.to_ned(lat_deg, lon_deg, alt_m)
        assert math.hypot(got_n - north_m, got_e - east_m) < 0.01
        assert hdg_deg == heading_deg and alt_m == sim.home[2]


def test_instance_argv_ports_and_workdirs(no_sitl_env: Path, tmp_path: Path) -> None:
    binary = _fake_binary(tmp_path / "arducopter")
    swarm = SitlSwarm(
        SitlSwarmConfig(
            n_vehicles=3, workdir=tmp_path / "w", base_port=23000, speedup=7, binary=binary, defaults=[]
        )
    )
    assert swarm.connections == ["tcp:127.0.0.1:23000", "tcp:127.0.0.1:23010", "tcp:127.0.0.1:23020"]
    second = swarm.instances[1]
    argv = second.argv
    assert argv[argv.index("--base-port") + 1] == "23010"
    assert argv.index("--base-port") < argv.index("-I")  # SITL: --base-port must come before -I
    assert argv[argv.index("-I") + 1] == "1" and argv[argv.index("--sysid") + 1] == "2"
    assert argv[argv.index("--speedup") + 1] == "7" and argv[argv.index("--model") + 1] == "+"
    # every other port SITL opens stays inside this instance's block of ten
    for flag in ("--rc-in-port", "--irlock-port", "--sim-port-in", "--sim-port-out"):
        assert 23010 < int(argv[argv.index(flag) + 1]) < 23020
    assert len({inst.workdir for inst in swarm.instances}) == 3
    assert "-w" in argv


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_vehicles": 0}, "vehicles must be"),
        ({"base_port": 65530}, "leaves no room"),
        ({"speedup": 0.0}, "speedup"),
        ({"home": (95.0, 0.0, 0.0, 0.0)}, "not a valid"),
        ({"layout": "ring"}, "layout"),
    ],
)
def test_bad_swarm_config(kwargs: dict[str, object], message: str, tmp_path: Path) -> None:
    config = {"n_vehicles": 2, "workdir": tmp_path, **kwargs}
    with pytest.raises(SitlConfigError, match=message):
        SitlSwarmConfig(**config).validate()  # type: ignore[arg-type]


def test_run_sitl_errors_are_one_line_exit_2(no_sitl_env: Path, tmp_path: Path) -> None:
    err = io.StringIO()
    assert run_sitl(SitlOptions(vehicles=2, workdir=tmp_path), stdout=io.StringIO(), stderr=err) == 2
    assert err.getvalue().count("\n") == 1 and "SITL binary not found" in err.getvalue()
    binary = _fake_binary(tmp_path / "arducopter")
    for kwargs in ({"home": "nowhere"}, {"vehicles": 0}, {"base_port": 70000}):
        err = io.StringIO()
        options = SitlOptions(workdir=tmp_path, sitl_binary=binary, **kwargs)  # type: ignore[arg-type]
        code = run_sitl(options, stdout=io.StringIO(), stderr=err)
        assert code == 2, kwargs
        assert err.getvalue().startswith("error: ") and err.getvalue().count("\n") == 1


def test_follow_params_map_the_slot_to_frd_offsets() -> None:
    params = follow_params(1, (-50.0, 10.0), 2.0)  # 50 m left, 10 m ahead, 2 m below
    assert params["FOLL_OFS_X"] == 10.0 and params["FOLL_OFS_Y"] == -50.0 and params["FOLL_OFS_Z"] == 2.0
    assert params["FOLL_OFS_TYPE"] == 1.0 and params["FOLL_SYSID"] == 1.0 and params["FOLL_ACCEL_H"] == 0.0
    assert next(iter(params)) == "FOLL_ENABLE"  # enabling first unhides the others
    assert params["FOLL_DIST_MAX"] >= 100.0
    with pytest.raises(ValueError, match="sysid"):
        follow_params(0, (1.0, 0.0))
    with pytest.raises(ValueError, match="finite"):
        follow_params(1, (math.nan, 0.0))


class _Collect:
    closed = False

    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, data: bytes) -> None:
        self.data += data


def test_lead_relay_speaks_as_the_master() -> None:
    stream = _Collect()
    relay = LeadRelay(stream, master_sysid=7, home_alt_amsl_m=10.0)
    packet = wire.StatePacket(
        sysid=7, role=wire.Role.MASTER, seq=1, time_boot_ms=123456, utc_us=1, lat_e7=394825000,
        lon_e7=-3465000, alt_rel_m=20.0, vel_n_m_s=5.0, vel_e_m_s=-1.25, vel_d_m_s=0.5,
        heading_rad=math.radians(350.0),
    )  # fmt: skip
    relay.position(packet)
    relay.heartbeat()
    parser = mavlink.MAVLink(None)
    messages = parser.parse_buffer(bytes(stream.data)) or []
    assert [m.get_type() for m in messages] == ["GLOBAL_POSITION_INT", "HEARTBEAT"]
    assert all(m.get_srcSystem() == 7 for m in messages)  # AP_Follow needs sender sysid == FOLL_SYSID
    gpi = messages[0]
    assert (gpi.lat, gpi.lon, gpi.relative_alt, gpi.alt) == (394825000, -3465000, 20000, 30000)
    assert (gpi.vx, gpi.vy, gpi.vz, gpi.hdg, gpi.time_boot_ms) == (500, -125, 50, 35000, 123456)


# ------------------------------------------------------------------------------------ real SITL processes
def processes_in(folder: Path) -> list[int]:
    """PIDs of live processes whose working directory is inside ``folder`` (SITL runs in its workdir)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cwd = Path(os.readlink(entry / "cwd"))
        except OSError:
            continue
        if cwd == folder or folder in cwd.parents:
            pids.append(int(entry.name))
    return pids


def _supervisor(workdir: Path, base_port: int, vehicles: int = 2) -> subprocess.Popen[str]:
    code = (
        "import sys; from swarm_follow.sitl import SitlOptions, run_sitl; "
        f"sys.exit(run_sitl(SitlOptions(vehicles={vehicles}, base_port={base_port}, speedup=5, "
        f"workdir={str(workdir)!r})))"
    )
    return subprocess.Popen(
        [sys.executable, "-c", code],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=workdir.parent,
    )


def _read_vehicle_lines(proc: subprocess.Popen[str], n: int) -> list[str]:
    assert proc.stdout is not None
    lines: list[str] = []
    deadline_s = time.monotonic() + 30
    while len(lines) < n and time.monotonic() < deadline_s:
        line = proc.stdout.readline()
        if not line:
            break
        if "tcp:" in line:
            lines.append(line.strip())
    return lines


def _wait_gone(folder: Path, timeout_s: float = 10.0) -> list[int]:
    deadline_s = time.monotonic() + timeout_s
    while (left := processes_in(folder)) and time.monotonic() < deadline_s:
        time.sleep(0.1)
    return left


@pytest.mark.sitl
def test_sitl_command_prints_connections_and_stops_cleanly(sitl_binary: Path, tmp_path: Path) -> None:
    base = free_sitl_base_port(2)
    workdir = tmp_path / "sitl"
    proc = _supervisor(workdir, base)
    try:
        lines = _read_vehicle_lines(proc, 2)
        assert lines == [
            f"vehicle 1 (sysid 1): tcp:127.0.0.1:{base}",
            f"vehicle 2 (sysid 2): tcp:127.0.0.1:{base + 10}",
        ]
        assert {base, base + 10} <= _listening_tcp_ports()
        assert len(processes_in(workdir)) == 2
        assert (workdir / "vehicle1").is_dir() and (workdir / "vehicle2").is_dir()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert _wait_gone(workdir, 2.0) == []


@pytest.mark.sitl
@pytest.mark.parametrize("how", [signal.SIGINT, signal.SIGKILL])
def test_no_orphan_sitl_when_the_supervisor_goes(
    sitl_binary: Path, tmp_path: Path, how: signal.Signals
) -> None:
    """Ctrl-C stops every instance; even a SIGKILLed supervisor leaves none (PR_SET_PDEATHSIG)."""
    workdir = tmp_path / "sitl"
    proc = _supervisor(workdir, free_sitl_base_port(3), vehicles=3)
    try:
        assert len(_read_vehicle_lines(proc, 3)) == 3
        assert len(processes_in(workdir)) == 3
        proc.send_signal(how)
        proc.wait(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert _wait_gone(workdir) == []


@pytest.mark.sitl
async def test_swarm_context_manager_readiness(sitl_swarm: object, sitl_binary: Path, tmp_path: Path) -> None:
    """Two instances boot to ArduPilot-autotest readiness on their own sysids and ground slots 5 m apart."""
    from swarm_follow.mavlink.vehicle import horizontal_distance_m

    swarm = SitlSwarm(
        SitlSwarmConfig(
            n_vehicles=2,
            workdir=tmp_path / "w",
            base_port=free_sitl_base_port(2),
            speedup=10,
            binary=sitl_binary,
        )
    )
    async with swarm:
        pids = swarm.pids
        assert len(pids) == 2
        async with swarm.vehicles(ready=True, ready_timeout_s=90.0) as vehicles:
            assert [v.system_id for v in vehicles] == [1, 2]
            a, b = (v.position for v in vehicles)
            assert a is not None and b is not None
            assert horizontal_distance_m(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg) == pytest.approx(
                5.0, abs=0.5
            )
            assert await vehicles[0].get_param("GUID_TIMEOUT") == pytest.approx(3.0)
            assert await vehicles[1].get_param("FENCE_ENABLE") == 0.0  # the project's swarm.parm is loaded
    assert _wait_gone(tmp_path / "w", 2.0) == []


def test_named_locations() -> None:
    from swarm_follow.sitl import load_locations

    locations = load_locations()
    assert locations["UPV"] == "39.4825,-0.3465,10,0"
    assert "CMAC" in locations


@pytest.mark.sitl
async def test_cancelled_swarm_task_stops_its_instances(sitl_binary: Path, tmp_path: Path) -> None:
    """A task cancelled (as on Ctrl-C) inside ``async with SitlSwarm`` leaves no instance running."""
    import asyncio

    started = asyncio.Event()

    async def fly() -> None:
        config = SitlSwarmConfig(
            n_vehicles=2, workdir=tmp_path / "w", base_port=free_sitl_base_port(2), binary=sitl_binary
        )
        async with SitlSwarm(config):
            started.set()
            await asyncio.sleep(60)

    task = asyncio.create_task(fly())
    await asyncio.wait_for(started.wait(), timeout=20)
    assert len(processes_in(tmp_path / "w")) == 2
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert processes_in(tmp_path / "w") == []
