"""Executors: a local process pool and Ray run the same flights to the same results (only wall time
differs); bad executor settings are one-line errors."""

from __future__ import annotations

import math
import operator
from pathlib import Path
from typing import Any

import pytest

from swarm_follow import bench, executors, tune

WALL_CLOCK = ("wall_time_s", "speed_factor", "reference_us")


def same_row(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a.keys() == b.keys()
    for key in a.keys() - set(WALL_CLOCK):
        x, y = a[key], b[key]
        if isinstance(x, float) and math.isnan(x):
            assert isinstance(y, float) and math.isnan(y), key
        else:
            assert x == y, (key, x, y)


def test_a_local_pool_returns_every_result_and_a_crash_as_its_exception() -> None:
    with executors.LocalExecutor(2) as pool:
        out = executors.map_ordered(pool, operator.neg, [1, 2, 3])
        assert out == [-1, -2, -3]
        got = executors.map_ordered(pool, math.sqrt, [4.0, -1.0])
    assert got[0] == 2.0 and isinstance(got[1], ValueError)
    with executors.LocalExecutor(1) as inline:  # in this process
        assert executors.map_ordered(inline, operator.neg, [5]) == [-5]


@pytest.mark.parametrize(
    ("kind", "address", "needle"),
    [
        ("dask", None, "--executor must be one of local, ray"),
        ("local", "127.0.0.1:6379", "needs --executor ray"),
        ("ray", "http://x", "--address must be"),
        ("ray", "host:99999", "--address must be"),
    ],
)
def test_bad_executor_settings_are_refused(kind: str, address: str | None, needle: str) -> None:
    with pytest.raises(executors.ExecutorError, match=needle):
        executors.make_executor(kind, 2, address)


def test_addresses_are_auto_host_port_or_ray_client() -> None:
    for ok in ("auto", "127.0.0.1:6379", "head.local:6379", "ray://127.0.0.1:10001"):
        assert executors.check_address(ok) == ok


def test_bench_refuses_a_bad_executor_in_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    from swarm_follow.cli import main

    assert main(["bench", "--quick", "--executor", "dask", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["swarm-follow bench: --executor must be one of local, ray, got 'dask'"], err
    assert not any(tmp_path.iterdir())  # nothing started


def short_flight(tmp_path: Path) -> tune.TuneFlight:
    cfg = tune.TuneConfig(excerpt_s=15.0, train_missions=("zigzag",), train_periods_s=(0.2,), seed=5)
    flight = tune.set_flights(cfg, "train", {"kp_ne": 1.3}, excerpt=True)[1]  # loss 20 %: the seeded model
    assert flight.spec.loss == 0.2
    return flight


@pytest.mark.slow
@pytest.mark.timeout(1200)  # a local Ray's start and four short flights, on a loaded machine
def test_one_flight_gives_identical_results_locally_and_on_ray(tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="Ray is in the [tune] extra")
    flight = short_flight(tmp_path)
    spec = bench.FlightSpec(  # a bench flight too, on a short mission file
        controller="ffpid",
        estimator="kalman",
        mission=str(tune.mission_excerpt("square", 15.0, tmp_path)),
        period_s=0.5,
        loss=0.1,
        seed=2,
    )
    with executors.LocalExecutor(2) as pool:
        local = executors.map_ordered(pool, tune.fly_tune_flight, [flight, flight])
        bench_local = bench.run_flights([spec], 2, lambda _: None, executor=pool)
    with executors.RayExecutor(2) as ray_pool:
        on_ray = executors.map_ordered(ray_pool, tune.fly_tune_flight, [flight])
        bench_ray = bench.run_flights([spec], 2, lambda _: None, executor=ray_pool)
    assert local[0]["status"] == "ok" and math.isfinite(local[0]["rms_error_m"])
    same_row(local[0], local[1])  # a pure function of its settings and seed
    same_row(local[0], on_ray[0])
    assert bench_local[0].row["status"] == "ok"
    same_row(bench_local[0].row, bench_ray[0].row)
    for a, b in zip(bench_local[0].follower_rows, bench_ray[0].follower_rows, strict=True):
        same_row(a, b)
