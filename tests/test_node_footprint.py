"""A follower node process stays light (issue 17): the real ``swarm-follow node follower`` command imports no
plotting, control-design, dataframe or optimisation library on its way to connecting to its flight controller.

The process is started with ``python -X importtime`` and pointed at a loopback port nobody listens on; its
import log is read up to the line it prints just before it connects (nothing is flown, nothing is sent)."""

from __future__ import annotations

import subprocess
import sys

from swarm_follow.bench import STARTUP_READY_TEXT
from tests.helpers import free_base_port

HEAVY = ("pandas", "scipy", "matplotlib", "control", "filterpy", "textual")


def test_follower_node_process_imports_no_heavy_library() -> None:
    argv = [sys.executable, "-X", "importtime", "-m", "swarm_follow", "node", "follower"]
    argv += ["--connect", f"tcp:127.0.0.1:{free_base_port(1)}", "--slot", "0", "--uavs", "2"]
    argv += ["--broadcast", "127.255.255.255:17646"]
    process = subprocess.Popen(
        argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    imported: set[str] = set()
    ready = False
    try:
        assert process.stderr is not None
        for raw in process.stderr:
            line = raw.decode(errors="replace")
            if STARTUP_READY_TEXT in line:
                ready = True
                break
            if line.startswith("import time:") and "|" in line:
                imported.add(line.rsplit("|", 1)[1].strip().split(".")[0])
    finally:
        process.terminate()
        process.wait(timeout=30)
    assert ready, "the follower never reached its connect step"
    assert {"swarm_follow", "pymavlink", "numpy"} <= imported  # the import log was read
    assert imported.isdisjoint(HEAVY), sorted(imported.intersection(HEAVY))
