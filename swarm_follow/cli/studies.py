"""``swarm-follow bench`` and ``swarm-follow tune``: the studies that fly many virtual-time flights (the
bodies are :mod:`swarm_follow.bench` and :mod:`swarm_follow.tune`)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from swarm_follow.cli.app import app
from swarm_follow.cli.checks import fail, parse_params


@app.command()
def bench(
    controllers: Annotated[str | None, typer.Option(help="Comma-separated laws (default: all).")] = None,
    estimators: Annotated[str | None, typer.Option(help="Comma-separated estimators (default: all).")] = None,
    missions: Annotated[str | None, typer.Option(help="Missions, names or paths (default: shipped).")] = None,
    periods: Annotated[str, typer.Option(help="Broadcast periods, s.")] = "0.05,0.1,0.2,0.5,1.0",
    loss: Annotated[str, typer.Option(help="Packet loss, percent.")] = "0,10,30",
    latency: Annotated[str, typer.Option(help="Broadcast latencies, s.")] = "0,0.2",
    jitter: Annotated[str, typer.Option(help="Broadcast jitters, s.")] = "0,0.05",
    followers: Annotated[int, typer.Option(help="Followers per flight.")] = 1,
    quick: Annotated[bool, typer.Option(help="A one-minute subset.")] = False,
    full: Annotated[bool, typer.Option(help="The whole cross product instead of the pruned matrix.")] = False,
    realtime: Annotated[bool, typer.Option(help="Real processes and UDP instead of virtual time.")] = False,
    scale: Annotated[bool, typer.Option(help="Real-time scale runs (1, 5, 10, 20, 50 followers).")] = False,
    scale_counts: Annotated[str, typer.Option(help="Follower counts of the scale runs.")] = "1,5,10,20",
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("runs/bench"),
    workers: Annotated[int, typer.Option(help="Parallel flights (processes).")] = 2,
    seed: Annotated[int, typer.Option(help="Seed of the network model.")] = 0,
    backend: Annotated[str, typer.Option(help="embedded, or ardupilot (SITL; real time).")] = "embedded",
    faults: Annotated[bool, typer.Option(help="The fault-injection table instead of the matrix.")] = False,
    executor: Annotated[
        str, typer.Option(help="Where virtual-time flights run: local (processes) or ray.")
    ] = ("local"),
    address: Annotated[
        str | None,
        typer.Option(help="Ray cluster HOST:PORT, ray://HOST:PORT or auto (default: a local Ray)."),
    ] = None,
) -> None:
    """Benchmark the follower laws: controllers × estimators × missions × periods × loss × latency."""
    import argparse

    from swarm_follow import bench as bench_module

    if faults:
        from swarm_follow.faults import run_faults

        raise typer.Exit(run_faults(out, workers=max(1, workers)))

    try:
        periods_s = bench_module._floats(periods)
        losses = bench_module._percentages(loss)
        latencies_s = bench_module._floats(latency)
        jitters_s = bench_module._floats(jitter)
        counts = [int(v) for v in bench_module._floats(scale_counts)]
    except argparse.ArgumentTypeError as exc:
        fail(str(exc))
    if not 1 <= workers <= 64:
        fail(f"--workers must be between 1 and 64, got {workers}")
    if not 1 <= followers <= 50:
        fail(f"--followers must be between 1 and 50, got {followers}")
    code = bench_module.run_bench(
        controllers=bench_module._names(controllers) if controllers else None,
        estimators=bench_module._names(estimators) if estimators else None,
        missions=bench_module._names(missions) if missions else None,
        periods_s=periods_s, losses=losses, latencies_s=latencies_s, jitters_s=jitters_s,
        followers=followers, quick=quick, full=full, realtime=realtime, scale=scale, out_dir=out,
        workers=workers, seed=seed, scale_counts=counts, backend=backend, executor=executor, address=address,
    )  # fmt: skip
    raise typer.Exit(code)


# ---------------------------------------------------------------------------------------------------- tune
@app.command()
def tune(
    controller: Annotated[str, typer.Option(help="The law to tune (see `swarm-follow laws`).")] = "ffpid",
    trials: Annotated[int, typer.Option(help="Trials (parameter sets) in the study.")] = 50,
    executor: Annotated[str, typer.Option(help="Where flights run: local (processes) or ray.")] = "local",
    address: Annotated[
        str | None,
        typer.Option(help="Ray cluster HOST:PORT, ray://HOST:PORT or auto (default: a local Ray)."),
    ] = None,
    workers: Annotated[
        int, typer.Option(help="Parallel flights (local processes, or a local Ray's CPUs).")
    ] = 2,
    out: Annotated[
        Path, typer.Option(help="Study folder (study.db, best.json, report.md); resumed if there.")
    ] = (Path("runs/tune")),
    seed: Annotated[int, typer.Option(help="Seed of the sampler and of every flight's network model.")] = 0,
    objective: Annotated[str, typer.Option(help="rms, p95, max (slot error) or mix (--weights).")] = "rms",
    weights: Annotated[str, typer.Option(help="The mix: rms=W,p95=W,max=W.")] = "rms=1,p95=0.5,max=0.1",
    min_separation: Annotated[
        float, typer.Option(help="Constraint: a flight closer than this fails the trial, m.")
    ] = 5.0,
    estimator: Annotated[str, typer.Option(help="Master estimator of every flight.")] = "kalman",
    train_missions: Annotated[
        str, typer.Option(help="Training missions.")
    ] = "upv_followme,square,figure_eight,zigzag",
    train_periods: Annotated[str, typer.Option(help="Training broadcast periods, s.")] = "0.1,0.5",
    train_loss: Annotated[str, typer.Option(help="Training packet losses, percent.")] = "0,20",
    train_latency: Annotated[str, typer.Option(help="Training broadcast latencies, s.")] = "0",
    train_followers: Annotated[int, typer.Option(help="Followers per training flight.")] = 1,
    excerpt: Annotated[
        float, typer.Option(help="Training flights fly the first S seconds of each mission (0: all).")
    ] = 30.0,
    heldout_missions: Annotated[
        str, typer.Option(help="Held-out missions (flown whole).")
    ] = "rotation,aggressive",
    heldout_periods: Annotated[str, typer.Option(help="Held-out broadcast periods, s.")] = "0.2,1.0",
    heldout_loss: Annotated[str, typer.Option(help="Held-out packet losses, percent.")] = "10",
    heldout_latency: Annotated[str, typer.Option(help="Held-out broadcast latencies, s.")] = "0",
    heldout_followers: Annotated[int, typer.Option(help="Followers per held-out flight.")] = 1,
    train_spacing: Annotated[
        float, typer.Option(help="Formation spacing of the training flights, m.")
    ] = 15.0,
    heldout_spacing: Annotated[
        float, typer.Option(help="Formation spacing of the held-out flights, m.")
    ] = 15.0,
    parallel_trials: Annotated[
        int, typer.Option(help="Trials flown side by side (part of the study: fixed seed, same result).")
    ] = 4,
    flights_per_step: Annotated[
        int, typer.Option(help="A trial's training flights flown side by side before the pruner judges it.")
    ] = 2,
    no_prune: Annotated[
        bool, typer.Option(help="Fly every trial's every training flight (no pruning).")
    ] = False,
    quiet: Annotated[bool, typer.Option(help="No progress bar.")] = False,
) -> None:
    """Search a law's parameters (Optuna) on training flights; check the best on held-out flights."""
    import argparse

    from swarm_follow import bench as bench_module
    from swarm_follow import executors
    from swarm_follow import tune as tune_module

    try:
        axes = {
            "train": (
                bench_module._names(train_missions), bench_module._floats(train_periods),
                bench_module._percentages(train_loss), bench_module._floats(train_latency),
            ),
            "heldout": (
                bench_module._names(heldout_missions), bench_module._floats(heldout_periods),
                bench_module._percentages(heldout_loss), bench_module._floats(heldout_latency),
            ),
        }  # fmt: skip
        weight_pairs = parse_params("--weights", [w for w in weights.split(",") if w.strip()])
        cfg = tune_module.TuneConfig(
            controller=controller, estimator=estimator, trials=trials, seed=seed,
            objective=tune_module.Objective(objective, tuple(weight_pairs.items()), min_separation),
            train_missions=tuple(axes["train"][0]), train_periods_s=tuple(axes["train"][1]),
            train_losses=tuple(axes["train"][2]), train_latencies_s=tuple(axes["train"][3]),
            train_followers=train_followers, excerpt_s=excerpt,
            heldout_missions=tuple(axes["heldout"][0]), heldout_periods_s=tuple(axes["heldout"][1]),
            heldout_losses=tuple(axes["heldout"][2]), heldout_latencies_s=tuple(axes["heldout"][3]),
            heldout_followers=heldout_followers, train_spacing_m=train_spacing, heldout_spacing_m=heldout_spacing,
            parallel_trials=parallel_trials, flights_per_step=flights_per_step,
            prune=not no_prune,
        )  # fmt: skip
        tune_module.run_tune(cfg, out, executor=executor, workers=workers, address=address, quiet=quiet)
    except (argparse.ArgumentTypeError, tune_module.TuneError, executors.ExecutorError) as exc:
        fail(str(exc))
    except KeyboardInterrupt:
        print(f"swarm-follow tune: interrupted; run the same command again to continue the study in {out}",
              file=sys.stderr)  # fmt: skip
        raise typer.Exit(130) from None
