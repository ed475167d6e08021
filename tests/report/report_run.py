"""A real short virtual-time run folder, made once per test session, for the report and KML tests."""

from __future__ import annotations

import atexit
import contextlib
import io
import shutil
import tempfile
from functools import cache
from pathlib import Path

from swarm_follow import runner
from tests.helpers import Keyframe, write_velocity_mission

SPACING_M = 15.0
TAKEOFF_ALT_M = 12.0
HOME_ALT_M = 10.0
FOLLOWERS = 1

MISSION: list[Keyframe] = [(0, 0, 0), (1, 0, 0), (3, 4, 0), (12, 4, 0), (13, 0, 4), (18, 0, 4), (20, 0, 0)]
"""12 s north at 4 m/s, then 6 s east at 4 m/s (constant heading): a corner like the thesis' flight."""


def write_mission(directory: Path) -> Path:
    return write_velocity_mission(
        directory / "short_corner.csv", MISSION, "test mission: hold, north, turn east, stop"
    )


def settings(root: Path, mission: Path, **overrides: object) -> runner.RunSettings:
    values: dict[str, object] = dict(
        followers=FOLLOWERS,
        spacing_m=SPACING_M,
        mission=str(mission),
        takeoff_alt_m=TAKEOFF_ALT_M,
        log_root=root,
        live=False,
        home=(39.4825, -0.3465, HOME_ALT_M, 0.0),
    )
    values.update(overrides)
    return runner.RunSettings(**values)  # type: ignore[arg-type]


@cache
def _root() -> Path:
    root = Path(tempfile.mkdtemp(prefix="swarm_follow_report_"))
    atexit.register(shutil.rmtree, root, True)
    return root


@cache
def short_run_dir(controller: str = "ffpid") -> Path:
    """Fly the short mission in virtual time (``runner.run_virtual_swarm``) and return the run folder."""
    root = _root() / controller
    root.mkdir()
    s = settings(root, write_mission(_root()), controller=controller)
    with contextlib.redirect_stdout(io.StringIO()):
        code = runner.run_virtual_swarm(s)
    assert code == 0, f"the virtual run failed (exit code {code})"
    (run_dir,) = root.iterdir()
    return run_dir
