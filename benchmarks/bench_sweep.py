"""The sweep runner (`analysis.sweep`): its overhead per point on a trivial function, and a
40-point sweep of 0.25 s CPU-bound points in process, with 1 worker and with 2 (the speed-up
on this 2-core machine), on local worker processes (``jobs``: their start, from a forkserver
started in the warm-up, is timed) and on running local Dask clusters (their start, about
2-4 s, is set-up, not timed)."""

from __future__ import annotations

import atexit
import logging

POINTS_40 = [{"x": i, "seconds": 0.25} for i in range(40)]


def _client(workers: int):
    import os

    from distributed import Client, LocalCluster

    os.environ["OMP_NUM_THREADS"] = "1"
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.ERROR,
    )
    client = Client(cluster)
    atexit.register(cluster.close)
    atexit.register(client.close)
    return client


def cases():
    from stridelab.analysis.sweep import run_sweep
    from stridelab.testing.sweeps import busy, square

    one, two = _client(1), _client(2)
    tiny = [{"x": i} for i in range(200)]
    yield (
        "sweep: 200 trivial points, 2 workers (overhead per point x 200)",
        lambda: run_sweep(square, tiny, client=two),
        1,
    )
    yield (
        "sweep: 200 trivial points, 2 local workers (jobs=2, start timed)",
        lambda: run_sweep(square, tiny, jobs=2),
        1,
    )
    yield (
        "sweep: 40 points x 0.25 s CPU, in process (jobs=1)",
        lambda: run_sweep(busy, POINTS_40, jobs=1),
        1,
    )
    yield (
        "sweep: 40 points x 0.25 s CPU, 1 Dask worker",
        lambda: run_sweep(busy, POINTS_40, client=one),
        1,
    )
    yield (
        "sweep: 40 points x 0.25 s CPU, 2 Dask workers",
        lambda: run_sweep(busy, POINTS_40, client=two),
        1,
    )
    yield (
        "sweep: 40 points x 0.25 s CPU, 2 local workers (jobs=2)",
        lambda: run_sweep(busy, POINTS_40, jobs=2),
        1,
    )
