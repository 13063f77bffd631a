"""The sweep runner (`analysis.sweep`): Dask's overhead per point on a trivial function, and a
40-point sweep of 0.25 s CPU-bound points with 1 and 2 workers (the speed-up on this 2-core
machine; each figure includes starting the local cluster, about 3-4 s)."""

from __future__ import annotations

POINTS_40 = [{"x": i, "seconds": 0.25} for i in range(40)]


def cases():
    from stridelab.analysis.sweep import run_sweep, sweep_client
    from stridelab.testing.sweeps import busy, square

    tiny = [{"x": i} for i in range(200)]

    def overhead():
        with sweep_client(2, None, "bench") as client:
            run_sweep(square, tiny, client=client)

    yield "sweep: 200 trivial points on a running 2-worker cluster (+ its start)", overhead, 1
    yield "sweep: 40 points x 0.25 s CPU, in process (jobs=1)", \
        lambda: run_sweep(busy, POINTS_40, jobs=1), 1
    yield "sweep: 40 points x 0.25 s CPU, 1 Dask worker", lambda: _dask(busy, 1), 1
    yield "sweep: 40 points x 0.25 s CPU, 2 Dask workers", lambda: _dask(busy, 2), 1


def _dask(fn, workers: int):
    from stridelab.analysis.sweep import run_sweep, sweep_client

    with sweep_client(workers, None, "bench") as client:
        run_sweep(fn, POINTS_40, client=client)
