"""``swarm-follow bench`` and ``swarm-follow tune``: the studies that fly many virtual-time flights (the
bodies are :mod:`swarm_follow.bench` and :mod:`swarm_follow.tune`)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from swarm_follow.cli import options as opt
from swarm_follow.cli.app import app
from swarm_follow.cli.checks import fail, parse_params


@app.command(
    context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
    add_help_option=False,
)
def bench(ctx: typer.Context) -> None:
    """Benchmark the follower laws: controllers × estimators × missions × periods × loss × latency.

    Its options are declared once, in swarm_follow.bench.cli (`swarm-follow bench --help`)."""
    from swarm_follow.bench.cli import main as bench_main

    raise typer.Exit(bench_main(ctx.args))


# ---------------------------------------------------------------------------------------------------- tune
@app.command()
def tune(
    ctx: typer.Context,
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
        axes = {  # --train-loss 0,20 → train_losses (0.0, 0.2), ...
            f"{split}_{field}": tuple(parse(ctx.params[f"{split}_{option}"]))
            for split in ("train", "heldout")
            for field, option, parse in (
                ("missions", "missions", bench_module._names),
                ("periods_s", "periods", bench_module._floats),
                ("losses", "loss", bench_module._percentages),
                ("latencies_s", "latency", bench_module._floats),
            )
        }
        weight_pairs = parse_params("--weights", [w for w in weights.split(",") if w.strip()])
        cfg = opt.config_from(
            tune_module.TuneConfig, ctx.params, **axes, prune=not no_prune,
            objective=tune_module.Objective(objective, tuple(weight_pairs.items()), min_separation),
        )  # fmt: skip
        tune_module.run_tune(cfg, out, executor=executor, workers=workers, address=address, quiet=quiet)
    except (argparse.ArgumentTypeError, tune_module.TuneError, executors.ExecutorError) as exc:
        fail(str(exc))
    except KeyboardInterrupt:
        print(f"swarm-follow tune: interrupted; run the same command again to continue the study in {out}",
              file=sys.stderr)  # fmt: skip
        raise typer.Exit(130) from None
