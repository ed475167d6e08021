"""``swarm-follow bench --scale``: real-time runs of 1 to 50 followers, each process's CPU and memory
from /proc, a bare 10 ms sleep loop beside them as the baseline, the tick lateness and packet age read
from the run folders afterwards, and issue 17's real-time targets as checks (docs/design/bench.md)."""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from swarm_follow import missions, runlog, runner
from swarm_follow.bench.checks import Check, format_checks, not_evaluated
from swarm_follow.bench.flight import REALTIME_BASE_PORT, REALTIME_BROADCAST, describe_exception
from swarm_follow.bench.matrix import DEFAULT_ESTIMATOR, DEFAULT_LAW, FINE_PERIOD_S, REFERENCE_MISSION
from swarm_follow.bench.reference import REFERENCE_CSV, summarize_reference, write_every_period
from swarm_follow.bench.results import markdown_table

__all__ = [
    "BASELINE_CSV",
    "CPU_CSV",
    "STARTUP_READY_TEXT",
    "CpuSampler",
    "analyse_scale_run",
    "bare_sleep_lateness",
    "format_scale_row",
    "measure_node_startup",
    "read_proc_cpu",
    "read_proc_rss_mb",
    "run_scale",
    "scale_checks",
    "scale_markdown",
]

SCALE_COUNTS: tuple[int, ...] = (1, 5, 10, 20, 50)


BASELINE_PERIOD_S = 0.01


_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def read_proc_cpu(pid: int, proc_root: Path = Path("/proc")) -> tuple[float, float] | None:
    """``(cpu_s, age_s)`` of a process from ``/proc/<pid>/stat`` (utime + stime; age from its start time
    and ``/proc/uptime``), or None when it is gone."""
    try:
        stat = (proc_root / str(pid) / "stat").read_text()
        uptime_s = float((proc_root / "uptime").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None
    rest = stat.rsplit(")", 1)[-1].split()
    try:
        utime, stime, start = int(rest[11]), int(rest[12]), int(rest[19])
    except (IndexError, ValueError):
        return None
    return (utime + stime) / _CLK_TCK, uptime_s - start / _CLK_TCK


def read_proc_rss_mb(pid: int, proc_root: Path = Path("/proc")) -> tuple[float, float] | None:
    """``(rss_mb, peak_rss_mb)`` of a process (``VmRSS`` and ``VmHWM`` of ``/proc/<pid>/status``, MiB), or
    None when it is gone."""
    try:
        status = (proc_root / str(pid) / "status").read_text()
    except OSError:
        return None
    fields: dict[str, float] = {}
    for line in status.splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            with contextlib.suppress(ValueError, IndexError):
                fields[key] = float(value.split()[0]) / 1024.0  # kB
    if "VmRSS" not in fields:
        return None
    return fields["VmRSS"], fields.get("VmHWM", fields["VmRSS"])


@dataclass
class CpuSampler:
    """Keeps each named process's latest ``(cpu_s, age_s)``; ``cpu_fraction`` = cpu_s / age_s over its whole
    life; ``cpu_fraction_steady`` over the middle half of its life (for a node: in flight, its start-up,
    take-off and landing left out); and its peak resident memory (``rss_mb``, MiB; NaN where /proc has no
    status)."""

    proc_root: Path = Path("/proc")
    latest: dict[str, tuple[int, float, float]] = field(default_factory=dict)
    peak_rss_mb: dict[str, float] = field(default_factory=dict)
    history: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    """Every sample of each process: ``(age_s, cpu_s)``."""

    def sample(self, name: str, pid: int) -> None:
        got = read_proc_cpu(pid, self.proc_root)
        if got is not None:
            self.latest[name] = (pid, got[0], got[1])
            self.history.setdefault(name, []).append((got[1], got[0]))
        rss = read_proc_rss_mb(pid, self.proc_root)
        if rss is not None:
            self.peak_rss_mb[name] = max(self.peak_rss_mb.get(name, 0.0), rss[1])

    def steady_fraction(self, name: str) -> float:
        """CPU fraction between the first and the last sample within the middle half of the process's
        sampled life (NaN with fewer than two samples there)."""
        samples = self.history.get(name, [])
        if not samples:
            return math.nan
        age_s = samples[-1][0]
        window = [(a, c) for a, c in samples if 0.25 * age_s <= a <= 0.75 * age_s]
        if len(window) < 2 or window[-1][0] <= window[0][0]:
            return math.nan
        return (window[-1][1] - window[0][1]) / (window[-1][0] - window[0][0])

    def table(self) -> pd.DataFrame:
        return pd.DataFrame(
            [
                {
                    "process": n,
                    "pid": pid,
                    "cpu_s": c,
                    "age_s": a,
                    "cpu_fraction": c / a if a > 0 else math.nan,
                    "cpu_fraction_steady": self.steady_fraction(n),
                    "rss_mb": self.peak_rss_mb.get(n, math.nan),
                }
                for n, (pid, c, a) in sorted(self.latest.items())
            ],
            columns=["process", "pid", "cpu_s", "age_s", "cpu_fraction", "cpu_fraction_steady", "rss_mb"],
        )


CPU_CSV = "cpu.csv"
BASELINE_CSV = "baseline_lateness.csv"


async def bare_sleep_lateness(duration_s: float, path: Path, period_s: float = BASELINE_PERIOD_S) -> None:
    """The baseline: a bare ``period_s`` asyncio sleep loop on the same drift-free scheduler as the nodes
    (:class:`swarm_follow.clock.Ticker`), lateness of each tick appended to ``path`` about once a second."""
    with path.open("w", encoding="utf-8") as f:
        f.write("lateness_s\n")
        await write_every_period(f, period_s, duration_s, lambda ticker: f"{ticker.lateness_s:.6f}\n")


def _baseline_main(path: str, duration_s: float) -> None:  # pragma: no cover - runs in a child process
    asyncio.run(bare_sleep_lateness(float(duration_s), Path(path)))


def _p99(values: np.ndarray) -> float:
    v = values[np.isfinite(values)]
    return float(np.percentile(v, 99)) if v.size else math.nan


def analyse_scale_run(run_dir: Path | str) -> dict[str, Any]:
    """Read a scale run folder: p99/max tick lateness and p99 packet age over every follower (following
    phase for the age; all ticks for the lateness), CPU per process (``cpu.csv``), baseline lateness
    (``baseline_lateness.csv``), the machine's reference timings (``reference_work.csv``,
    :func:`swarm_follow.bench.reference.summarize_reference`). Missing parts give NaN or no key."""
    d = Path(run_dir)
    run = runlog.load_run(d)
    lateness, age = [], []
    for df in run.followers.values():
        if "tick_lateness_s" in df:
            lateness.append(df["tick_lateness_s"].to_numpy(float))
        if "master_age_s" in df:
            following = df["phase"].astype("string").eq("following").fillna(False).to_numpy(bool)
            age.append(df["master_age_s"].to_numpy(float)[following])
    lat = np.concatenate(lateness) if lateness else np.array([])
    ages = np.concatenate(age) if age else np.array([])
    out: dict[str, Any] = {
        "followers": len(run.followers),
        "p99_tick_lateness_s": _p99(lat),
        "max_tick_lateness_s": float(np.nanmax(lat)) if lat.size else math.nan,
        "p99_master_age_s": _p99(ages),
    }
    cpu_path = d / CPU_CSV
    if cpu_path.is_file():
        cpu = pd.read_csv(cpu_path)
        fol = cpu[cpu["process"].astype(str).str.startswith("follower")]
        out["cpu_follower_mean"] = float(fol["cpu_fraction"].mean()) if len(fol) else math.nan
        out["cpu_follower_max"] = float(fol["cpu_fraction"].max()) if len(fol) else math.nan
        if "cpu_fraction_steady" in fol:
            steady = fol["cpu_fraction_steady"]
            out["cpu_follower_steady_mean"] = float(steady.mean()) if len(fol) else math.nan
            out["cpu_follower_steady_max"] = float(steady.max()) if len(fol) else math.nan
        if "rss_mb" in fol:
            out["rss_follower_mb"] = float(fol["rss_mb"].mean()) if len(fol) else math.nan
            out["rss_follower_max_mb"] = float(fol["rss_mb"].max()) if len(fol) else math.nan
        for name in ("master", "simulator"):
            m = cpu[cpu["process"] == name]
            out[f"cpu_{name}"] = float(m["cpu_fraction"].iloc[0]) if len(m) else math.nan
    base_path = d / BASELINE_CSV
    if base_path.is_file():
        b = pd.read_csv(base_path)["lateness_s"].to_numpy(float)
        out["baseline_p99_lateness_s"] = _p99(b)
        out["baseline_max_lateness_s"] = float(np.nanmax(b)) if b.size else math.nan
        out["baseline_over_50ms_per_min"] = (
            float(np.sum(b > 0.05)) / (b.size * BASELINE_PERIOD_S / 60.0) if b.size else math.nan
        )
    reference_path = d / REFERENCE_CSV
    if reference_path.is_file():
        out.update(summarize_reference(reference_path))
    return out


STARTUP_READY_TEXT = "state broadcasts unauthenticated"
"""What ``swarm-follow node follower`` prints (unsigned, on loopback) once it has imported everything and
checked its options, just before it connects to its flight controller: the end of its start-up."""


async def measure_node_startup(
    port: int = REALTIME_BASE_PORT - 1, broadcast: str = "127.255.255.255:17649", timeout_s: float = 60.0
) -> dict[str, float]:
    """Start-up of one follower node process: seconds from spawning ``swarm-follow node follower`` to
    :data:`STARTUP_READY_TEXT` on its stderr (interpreter, imports, option checks; ``startup_s`` wall,
    ``startup_cpu_s`` its CPU time, which a loaded machine does not stretch), and its resident memory then
    (``startup_rss_mb``, MiB). Its flight controller address (loopback ``port``) has no listener, so it connects to
    nothing and sends nothing; it is terminated once measured. NaN when the line never came."""
    started_s = time.perf_counter()
    process = await asyncio.create_subprocess_exec(
        sys.executable, "-P", "-m", "swarm_follow", "node", "follower", "--connect", f"tcp:127.0.0.1:{port}",
        "--slot", "0", "--uavs", "2", "--broadcast", broadcast,
        stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    out = {"startup_s": math.nan, "startup_cpu_s": math.nan, "startup_rss_mb": math.nan}
    try:
        assert process.stderr is not None
        async with asyncio.timeout(timeout_s):
            while line := await process.stderr.readline():
                if STARTUP_READY_TEXT in line.decode(errors="replace"):
                    out["startup_s"] = time.perf_counter() - started_s
                    rss, cpu = read_proc_rss_mb(process.pid), read_proc_cpu(process.pid)
                    if rss is not None:
                        out["startup_rss_mb"] = rss[0]
                    if cpu is not None:
                        out["startup_cpu_s"] = cpu[0]
                    break
    except TimeoutError:
        pass
    finally:
        if process.returncode is None:
            process.terminate()
        await process.wait()
    return out


FOLLOWER_CPU_TARGET = 0.02
"""Issue 17: a follower node ≤ 2 % of a core at 10 Hz control and 10 Hz broadcast."""
SCALE_TARGET_FOLLOWERS = 50
LATENESS_MARGIN_S = 0.010
"""Issue 17: with 50 followers, p99 tick lateness within 10 ms of the bare 10 ms sleep loop's."""


def scale_checks(table: pd.DataFrame) -> list[Check]:
    """Issue 17's real-time targets from a ``bench --scale`` table: CPU per follower in flight (the worst
    run's mean over its followers; over its life for a table without in-flight figures), p99 tick lateness
    with 50 followers against the bare loop measured in that run,
    and the follower's resident memory and start-up time and the machine's reference timings (measured, no
    target)."""
    checks: list[Check] = []
    ok = table[table["status"].astype(str).eq("ok")] if "status" in table else table
    claim = f"a follower node ≤ {100 * FOLLOWER_CPU_TARGET:g} % of a core at 10 Hz control and broadcast"
    # In flight (the middle half of each follower's life) where the run has it; its start-up is measured
    # on its own (follower_startup_cpu) and its whole life beside it (follower_cpu_lifetime).
    steady = "cpu_follower_steady_mean" in ok and ok["cpu_follower_steady_mean"].notna().any()
    column, span = (
        ("cpu_follower_steady_mean", "in flight") if steady else ("cpu_follower_mean", "over its life")
    )
    cpu = ok[column].dropna() if column in ok else pd.Series(dtype=float)
    runs = ", ".join(str(int(n)) for n in ok["followers"]) if "followers" in ok else "?"
    if len(cpu):
        worst = float(cpu.max())
        detail = f"worst run {100 * worst:.1f} % {span} (runs with {runs} followers)"
        status = "PASS" if worst <= FOLLOWER_CPU_TARGET else "FAIL"
        checks.append(Check("follower_cpu", claim, status, detail, worst, FOLLOWER_CPU_TARGET))
    else:
        checks.append(not_evaluated("follower_cpu", claim, "an ok scale run with CPU samples"))
    lifetime = ok["cpu_follower_mean"].dropna() if steady else pd.Series(dtype=float)
    if len(lifetime):
        worst = float(lifetime.max())
        what = "a follower node's CPU over its whole life (start-up, take-off and landing included)"
        checks.append(
            Check("follower_cpu_lifetime", what, "MEASURED", f"worst run {100 * worst:.1f} %", worst)
        )
    n = SCALE_TARGET_FOLLOWERS
    claim = f"{n} followers in real time: p99 tick lateness ≤ bare 10 ms loop's p99 + {1000 * LATENESS_MARGIN_S:g} ms"
    big = ok[ok["followers"] == n] if "followers" in ok else ok.iloc[0:0]
    if len(big) and {"p99_tick_lateness_s", "baseline_p99_lateness_s"} <= set(big.columns):
        lat, base = float(big["p99_tick_lateness_s"].iloc[0]), float(big["baseline_p99_lateness_s"].iloc[0])
        excess = lat - base
        detail = f"p99 {1000 * lat:.1f} ms, bare loop p99 {1000 * base:.1f} ms: {1000 * excess:+.1f} ms"
        status = "PASS" if math.isfinite(excess) and excess <= LATENESS_MARGIN_S else "FAIL"
        checks.append(Check("scale_50_lateness", claim, status, detail, excess, LATENESS_MARGIN_S))
    elif "followers" in table and (table["followers"] == n).any():
        status_text = str(table.loc[table["followers"] == n, "status"].iloc[0])
        checks.append(Check("scale_50_lateness", claim, "FAIL", f"the run with {n} followers: {status_text}"))
    else:
        checks.append(not_evaluated("scale_50_lateness", claim, f"an ok run with {n} followers"))
    for name, col, what, fmt in (
        ("follower_rss", "rss_follower_max_mb", "peak resident memory of a follower node", "{:.1f} MiB"),
        (
            "follower_startup",
            "startup_s",
            "start-up of a follower node (spawn to ready to connect), wall",
            "{:.2f} s",
        ),
        ("follower_startup_cpu", "startup_cpu_s", "start-up of a follower node, its CPU time", "{:.2f} s"),
    ):
        values = table[col].dropna() if col in table else pd.Series(dtype=float)
        if len(values):
            v = float(values.max())
            checks.append(Check(name, what, "MEASURED", fmt.format(v), v))
        else:
            checks.append(not_evaluated(name, what, col))
    what = "the machine during the runs: a fixed piece of work's CPU time, back to back and once every 100 ms"
    if {"reference_back_to_back_us", "reference_paced_us"} <= set(table.columns):
        runs = table.dropna(subset=["reference_back_to_back_us", "reference_paced_us"])
        if len(runs):
            parts = [
                f"{int(r.followers)} followers: {r.reference_back_to_back_us:.0f} / {r.reference_paced_us:.0f} µs"
                for r in runs.itertuples()
            ]
            paced = float(runs["reference_paced_us"].max())
            checks.append(Check("machine_reference", what, "MEASURED", "; ".join(parts), paced))
    if not any(c.name == "machine_reference" for c in checks):
        checks.append(not_evaluated("machine_reference", what, "a run with its reference timings"))
    return checks


async def _scale_one(realtime: runner.RealtimeRun, duration_s: float) -> int:
    """Run one real-time swarm while sampling CPU, with the baseline loop and the machine's reference timing
    (:mod:`swarm_follow.bench.reference`) in processes of their own beside it."""
    sampler = CpuSampler()
    folder = realtime.folder.directory
    children: list[asyncio.subprocess.Process] = []

    async def start(code: str, path: Path) -> asyncio.subprocess.Process:
        child = await asyncio.create_subprocess_exec(
            sys.executable, "-P", "-c", code, str(path), str(duration_s), stdin=asyncio.subprocess.DEVNULL
        )
        children.append(child)
        return child

    async def sample() -> None:
        while True:
            nodes = ([realtime.sim] if realtime.sim is not None else []) + list(realtime.nodes)
            for node in nodes:
                sampler.sample(node.name, node.process.pid)
            sampler.sample("baseline", baseline.pid)
            await asyncio.sleep(1.0)

    try:
        baseline = await start(
            "import sys; from swarm_follow.bench.scale import _baseline_main; _baseline_main(sys.argv[1], sys.argv[2])",
            folder / BASELINE_CSV,
        )
        sampler.sample("baseline", baseline.pid)
        await start(
            "import sys; from swarm_follow.bench.reference import reference_main; reference_main(sys.argv[1], sys.argv[2])",
            folder / REFERENCE_CSV,
        )
        sampling = asyncio.create_task(sample())
        try:
            code = await realtime.run()
        finally:
            sampling.cancel()
    finally:
        for child in children:
            if child.returncode is None:
                child.terminate()
            await child.wait()
        sampler.table().to_csv(folder / CPU_CSV, index=False)
    return code


def scale_settings(
    followers: int, *, mission: str, controller: str, estimator: str, period_s: float, out_dir: Path, seed: int,
    backend: str,
) -> runner.RunSettings:  # fmt: skip
    """The real-time run of one scale size (validated): on loopback, logs under ``out_dir/scale_runs``. The
    defaults of the arguments are :func:`run_scale`'s."""
    settings = runner.RunSettings(
        followers=followers,
        mission=mission,
        controller=controller,
        estimator=estimator,
        period_s=period_s,
        live=False,
        log_root=Path(out_dir) / "scale_runs",
        seed=seed,
        base_port=REALTIME_BASE_PORT,
        broadcast=REALTIME_BROADCAST,
        backend=backend,
    )
    settings.validate()
    return settings


def run_scale(
    counts: Sequence[int] = SCALE_COUNTS,
    *,
    mission: str = REFERENCE_MISSION,
    controller: str = DEFAULT_LAW,
    estimator: str = DEFAULT_ESTIMATOR,
    period_s: float = FINE_PERIOD_S,
    out_dir: Path = Path("runs/bench"),
    seed: int = 0,
    backend: str = "embedded",
) -> list[dict[str, Any]]:
    """Real-time scale runs (docs/design/bench.md); writes ``scale.csv`` and ``scale.md`` into ``out_dir``.
    ``backend``: the embedded simulator, or ArduPilot SITL (``ardupilot``: one ``arducopter`` per vehicle,
    whose own CPU is not sampled; the simulator column is then the launcher that supervises them)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    track = missions.load_mission(missions.find_mission(mission))
    duration_s = float(getattr(track, "duration_s", 600.0)) + 300.0
    results: list[dict[str, Any]] = []
    startup = asyncio.run(measure_node_startup())
    print(
        f"follower node start-up: {startup['startup_s']:.2f} s to ready ({startup['startup_cpu_s']:.2f} s CPU), "
        f"{startup['startup_rss_mb']:.0f} MiB resident"
    )
    for n in counts:
        settings = scale_settings(
            int(n),
            mission=mission,
            controller=controller,
            estimator=estimator,
            period_s=period_s,
            out_dir=out_dir,
            seed=seed,
            backend=backend,
        )
        started_s = time.perf_counter()
        realtime = runner.RealtimeRun(settings)
        row: dict[str, Any] = {
            "followers": int(n),
            "backend": settings.backend,
            "run_dir": str(realtime.folder.directory),
            **startup,
        }
        try:
            code = asyncio.run(_scale_one(realtime, duration_s))
            row["status"] = "ok" if code == 0 else f"exit {code}"
        except Exception as exc:  # report and go on with the next size
            row["status"] = f"failed: {describe_exception(exc)}"
        row["wall_time_s"] = time.perf_counter() - started_s
        try:
            row.update(analyse_scale_run(realtime.folder.directory))
        except runlog.RunLogError as exc:
            row["status"] = f"{row['status']}; no logs: {exc}"
        results.append(row)
        print(format_scale_row(row))
    table = pd.DataFrame(results)
    table.to_csv(out_dir / "scale.csv", index=False)
    checks = scale_checks(table)
    print(format_checks(checks))
    (out_dir / "scale.md").write_text(scale_markdown(table, checks), encoding="utf-8")
    return results


def format_scale_row(row: Mapping[str, Any]) -> str:
    def ms(key: str) -> str:
        v = row.get(key, math.nan)
        return f"{1000 * v:.1f} ms" if isinstance(v, float) and math.isfinite(v) else "–"

    def pct(key: str) -> str:
        v = row.get(key, math.nan)
        return f"{100 * v:.1f} %" if isinstance(v, float) and math.isfinite(v) else "–"

    def us(key: str) -> str:
        v = row.get(key, math.nan)
        return f"{v:.0f} µs" if isinstance(v, float) and math.isfinite(v) else "–"

    # on SITL the sampled "simulator" process is the launcher that supervises the arducopter processes
    simulator = "SITL launcher" if row.get("backend") == "ardupilot" else "simulator"
    target = row.get("p99_tick_lateness_s", math.nan)
    met = "met" if isinstance(target, float) and target <= 0.020 else "not met"
    return (
        f"{row['followers']:>3} followers ({row.get('backend', 'embedded')}): p99 tick lateness {ms('p99_tick_lateness_s')} ({met}, target ≤ 20 ms; "
        f"bare 10 ms loop p99 {ms('baseline_p99_lateness_s')}), p99 packet age {ms('p99_master_age_s')}, "
        f"CPU per follower {pct('cpu_follower_steady_mean')} in flight, {pct('cpu_follower_mean')} over its "
        f"life (max {pct('cpu_follower_max')}), {simulator} "
        f"{pct('cpu_simulator')}, master {pct('cpu_master')}; machine: reference work "
        f"{us('reference_back_to_back_us')} back to back, {us('reference_paced_us')} at 10 Hz; {row.get('status')}"
    )


def scale_markdown(table: pd.DataFrame, checks: Sequence[Check] = ()) -> str:
    cols = (
        ("followers", "followers", "d"),
        ("backend", "backend", "s"),
        ("p99_tick_lateness_s", "p99 tick lateness s", ".4f"),
        ("max_tick_lateness_s", "max tick lateness s", ".3f"),
        ("baseline_p99_lateness_s", "bare loop p99 s", ".4f"),
        ("baseline_max_lateness_s", "bare loop max s", ".3f"),
        ("p99_master_age_s", "p99 packet age s", ".3f"),
        ("cpu_follower_steady_mean", "CPU/follower in flight", ".3f"),
        ("cpu_follower_mean", "CPU/follower", ".3f"),
        ("cpu_follower_max", "CPU/follower max", ".3f"),
        ("cpu_simulator", "CPU simulator", ".3f"),
        ("cpu_master", "CPU master", ".3f"),
        ("rss_follower_max_mb", "RSS/follower max MiB", ".0f"),
        ("reference_back_to_back_us", "reference work µs", ".0f"),
        ("reference_paced_us", "reference work at 10 Hz µs", ".0f"),
        ("status", "status", "s"),
    )
    text = "# swarm-follow bench --scale (real time)\n\n" + markdown_table(table, cols)
    if checks:
        text += "\n\n| status | check | claim | measured |\n|---|---|---|---|\n"
        text += "\n".join(f"| {c.status} | {c.name} | {c.claim} | {c.detail} |" for c in checks) + "\n"
    return text
