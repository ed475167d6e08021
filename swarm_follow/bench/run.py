"""``swarm-follow bench``'s driver: fly the matrix on an executor with a progress bar (resumable), write
every output, print the checks (:func:`run_bench`); :func:`report` re-evaluates an earlier bench."""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from swarm_follow import executors, runlog
from swarm_follow.bench.checks import (
    evaluate_reproduction,
    evaluate_targets,
    format_checks,
    mission_report,
    speed_summary,
)
from swarm_follow.bench.flight import (
    FlightOutcome,
    RealtimeFlyer,
    describe_exception,
    empty_outcome,
    fly_spec,
)
from swarm_follow.bench.matrix import (
    DEFAULT_ESTIMATOR,
    DEFAULT_LAW,
    DEFAULT_PERIODS_S,
    FINE_PERIOD_S,
    MISSION_FOLLOWERS,
    REFERENCE_MISSION,
    THESIS_PERIOD_S,
    BenchError,
    FlightSpec,
    base_value,
    build_matrix,
)
from swarm_follow.bench.plots import error_vs_time_flights, write_plots
from swarm_follow.bench.results import (
    CHECKS_JSON,
    ERRORS_CSV,
    FLIGHTS_CSV,
    REPORT_MD,
    load_outcomes,
    load_rows,
    markdown_report,
    write_results,
)
from swarm_follow.bench.scale import SCALE_COUNTS, run_scale

__all__ = [
    "finish_bench",
    "report",
    "run_bench",
    "run_flights",
]


def run_flights(
    specs: Sequence[FlightSpec],
    workers: int,
    on_done: Callable[[FlightOutcome], None],
    flyer: Callable[[FlightSpec], FlightOutcome] = fly_spec,
    executor: executors.Executor | None = None,
) -> list[FlightOutcome]:
    """Fly every spec with a progress bar, on ``executor`` (default: a local pool of ``workers`` processes;
    1 = in this process)."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    console = Console(stderr=True)
    outcomes: dict[str, FlightOutcome] = {}
    with Progress(
        TextColumn("[bold]bench[/bold] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    ) as progress:
        task = progress.add_task("flights", total=len(specs))

        def done(outcome: FlightOutcome) -> None:
            outcomes[outcome.row["flight_id"]] = outcome
            r = outcome.row
            progress.console.print(
                f"{r['status']:>7} {r['flight_id']}: RMS {r['rms_error_m']:.2f} m, {r['speed_factor']:.0f}×"
                + (f" ({r['message']})" if r["message"] else ""),
                soft_wrap=True,
                markup=False,
            )
            progress.advance(task)
            on_done(outcome)

        own = executor is None
        pool = executors.LocalExecutor(workers) if executor is None else executor
        try:
            for i, result in pool.imap_unordered(flyer, specs):
                if isinstance(result, BaseException):  # a crashed worker: record, go on
                    result = empty_outcome(specs[i], "failed", f"worker: {describe_exception(result)}")
                done(result)
        finally:
            if own:
                pool.close()
    return [outcomes[s.flight_id] for s in specs if s.flight_id in outcomes]


def _series_ids(rows: pd.DataFrame) -> set[str]:
    ids: set[str] = set()
    for period_s in (THESIS_PERIOD_S, FINE_PERIOD_S):
        picked = error_vs_time_flights(rows, period_s)
        if not picked.empty:
            ids |= set(picked["flight_id"])
    return ids


def finish_bench(outcomes: Sequence[FlightOutcome], out_dir: Path, *, quiet: bool = False) -> dict[str, Any]:
    """Write every output of a finished (or interrupted) bench and print the checks."""
    rows = pd.DataFrame([o.row for o in outcomes])
    rows = write_results(outcomes, out_dir, series_ids=_series_ids(rows))
    return report(out_dir, rows=rows, quiet=quiet)


def report(out_dir: Path | str, *, rows: pd.DataFrame | None = None, quiet: bool = False) -> dict[str, Any]:
    """Evaluate and write bench.md, the figures and checks.json from the results in ``out_dir``
    (flights.csv and errors.csv; ``rows`` if given): also re-evaluates an earlier bench without flying."""
    out_dir = Path(out_dir)
    rows = load_rows(out_dir) if rows is None else rows
    errors_path = out_dir / ERRORS_CSV
    errors = pd.read_csv(errors_path) if errors_path.is_file() else pd.DataFrame()
    repro = evaluate_reproduction(rows)
    targets = evaluate_targets(rows)
    (out_dir / REPORT_MD).write_text(markdown_report(rows, repro, targets), encoding="utf-8")
    plots = write_plots(rows, errors, out_dir)
    checks = {
        "reproduction": [dataclasses.asdict(c) for c in repro],
        "targets": [dataclasses.asdict(c) for c in targets],
        "speed": speed_summary(rows),
    }
    runlog.RunFolder(out_dir).write_json(CHECKS_JSON, checks)
    if not quiet:
        print("Reproduction of the thesis (upv_followme, period 1.0 s):")
        print(format_checks(repro))
        print("Targets:")
        print(format_checks(targets))
        mr = mission_report(rows)
        if not mr.empty:
            print(f"Missions ({DEFAULT_LAW}, {MISSION_FOLLOWERS} followers, 0.1 s):")
            for _, r in mr.iterrows():
                print(f"  {r['mission']:>14}: p95 {r['p95_error_m']:.2f} m, {r['limit_reason']}")
        print(f"Virtual-time speed: {speed_summary(rows)}")
        print(f"results: {out_dir / FLIGHTS_CSV}, {out_dir / REPORT_MD}, {len(plots)} figures")
    return {"rows": rows, "reproduction": repro, "targets": targets, "plots": plots}


def run_bench(
    *,
    realtime: bool = False,
    scale: bool = False,
    out_dir: Path | str = Path("runs/bench"),
    workers: int = 2,
    seed: int = 0,
    scale_counts: Sequence[int] = SCALE_COUNTS,
    resume: bool = False,
    backend: str = "embedded",
    executor: str = "local",
    address: str | None = None,
    **matrix: Any,
) -> int:
    """``swarm-follow bench``: fly the matrix, write the outputs, print the checks. Returns the exit code:
    0 when every flight flew (targets not met are results, not errors), 1 if any failed, 2 on bad settings.

    ``matrix``: :func:`build_matrix`'s keyword arguments (the axes, ``followers``, ``quick``, ``full``), its
    defaults where not given; ``seed`` goes to it too.
    ``realtime``: the same matrix over real processes (:class:`swarm_follow.runner.RealtimeRun`), one flight
    at a time; flights with loss or latency (modelled in virtual time only) are skipped. ``scale``: the
    real-time scale runs (:func:`run_scale`) instead of the matrix. ``resume``: keep the flights already in
    ``out_dir``'s flights.csv (ok or failed; skipped ones are flown again) and fly only the others.
    ``executor``/``address``: where the virtual-time flights run (:mod:`swarm_follow.executors`: a local
    pool of ``workers`` processes, or Ray)."""
    out = Path(out_dir)
    if backend not in ("embedded", "ardupilot"):
        print(f"bench: --backend must be embedded or ardupilot, got {backend!r}", file=sys.stderr)
        return 2
    try:
        if scale:
            mission = (matrix.get("missions") or [REFERENCE_MISSION])[0]
            law = (matrix.get("controllers") or [DEFAULT_LAW])[0]
            est = (matrix.get("estimators") or [DEFAULT_ESTIMATOR])[0]
            period = base_value([float(p) for p in matrix.get("periods_s", DEFAULT_PERIODS_S)], FINE_PERIOD_S)
            results = run_scale(
                scale_counts,
                mission=mission,
                controller=law,
                estimator=est,
                period_s=period,
                out_dir=out,
                seed=seed,
                backend=backend,
            )
            return 0 if all(r.get("status") == "ok" for r in results) else 1
        specs = build_matrix(seed=seed, **matrix)
        if workers < 1:
            raise BenchError(f"workers must be ≥ 1, got {workers}")
        executors.make_executor(executor, workers, address, check_only=True)
    except (BenchError, ValueError) as exc:
        print(f"swarm-follow bench: {exc}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    previous: dict[str, FlightOutcome] = {}
    if resume and (out / FLIGHTS_CSV).is_file():
        previous = {
            o.row["flight_id"]: o for o in load_outcomes(out) if str(o.row.get("status")) in ("ok", "failed")
        }
        specs = [s for s in specs if s.flight_id not in previous]
    print(
        f"bench: {len(specs)} flights to fly ({len(previous)} kept from {out}), {workers} worker(s)",
        file=sys.stderr,
    )
    done: list[FlightOutcome] = list(previous.values())
    flyer: Callable[[FlightSpec], FlightOutcome] = fly_spec
    if realtime or backend == "ardupilot":
        flyer = RealtimeFlyer(out / "runs", backend)
        workers = 1

    def partial(outcome: FlightOutcome) -> None:
        done.append(outcome)
        pd.DataFrame([o.row for o in done]).to_csv(out / FLIGHTS_CSV, index=False)

    try:
        pool = executors.make_executor("local" if flyer is not fly_spec else executor, workers, address)
    except executors.ExecutorError as exc:
        print(f"swarm-follow bench: {exc}", file=sys.stderr)
        return 2
    try:
        outcomes = [*previous.values(), *run_flights(specs, workers, partial, flyer, pool)]
    except KeyboardInterrupt:
        print("bench interrupted: writing the flights done so far", file=sys.stderr)
        finish_bench(done, out)
        return 130
    finally:
        pool.close()
    finish_bench(outcomes, out)
    return 0 if all(o.row["status"] in ("ok", "skipped") for o in outcomes) else 1
