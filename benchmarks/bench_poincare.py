"""The restricted Poincaré map (`analysis.poincare`): one M1's A_z (7 map evaluations, in this
process), and the Fig. 5 scan end to end, start-up included (`stridelab poincare --scan
6=-2:10:13`, 13 points): the command on 2 local worker processes, and the same sweep on a
2-worker Dask LocalCluster (what the command used before). Each end-to-end run is a fresh
process; the report prints the median wall time and the median CPU of the whole process tree
(workers and forkserver included) over 3 interleaved runs of each."""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

#: runs a command and prints "wall cpu" for its whole process tree: as a child subreaper it
#: inherits the orphans (a forkserver and the workers it reaped) and reaps them itself
_TREE_TIME = r"""
import ctypes, os, resource, subprocess, sys, time
ctypes.CDLL(None).prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER
t = time.perf_counter()
p = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
wall = time.perf_counter() - t
while True:
    try:
        os.wait()
    except ChildProcessError:
        break
r = resource.getrusage(resource.RUSAGE_CHILDREN)
if p.returncode:
    sys.exit(p.stderr[-2000:])
print(wall, r.ru_utime + r.ru_stime)
"""

_DASK = r"""
import sys
import numpy as np
from stridelab.analysis.poincare import linearize_point
from stridelab.analysis.sweep import run_sweep, sweep_client
if __name__ == "__main__":
    pts = [{"m1": [0.0] * 5 + [float(v)] + [0.0] * 4, "gait": None}
           for v in np.linspace(-2, 10, 13)]
    with sweep_client(2, label="poincare") as c:
        run_sweep(linearize_point, pts, out=sys.argv[1], client=c)
"""


def _scan_report(repeats: int = 3) -> None:
    if not sys.platform.startswith("linux"):
        print("  (the process-tree CPU needs Linux's child subreaper)")
        return
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp, "dask_scan.py")
        script.write_text(_DASK)
        variants = {
            "stridelab poincare --scan 6=-2:10:13 (2 local workers)": lambda out: [
                sys.executable,
                "-m",
                "stridelab.cli",
                "poincare",
                "--scan",
                "6=-2:10:13",
                "--jobs",
                "2",
                "--out",
                out,
            ],
            "the same 13 points on a 2-worker Dask LocalCluster": lambda out: [
                sys.executable,
                str(script),
                out,
            ],
        }
        env = dict(os.environ, OMP_NUM_THREADS="1")
        got: dict[str, list[tuple[float, float]]] = {k: [] for k in variants}
        for i in range(repeats):
            for label, cmd in variants.items():
                out = str(Path(tmp, f"r{i}-{len(got[label])}.jsonl"))
                so = subprocess.run(
                    [sys.executable, "-c", _TREE_TIME, *cmd(out)],
                    env=env,
                    capture_output=True,
                    text=True,
                    check=True,
                ).stdout
                wall, cpu = (float(v) for v in so.split())
                got[label].append((wall, cpu))
        for label, runs in got.items():
            walls, cpus = [w for w, _ in runs], [c for _, c in runs]
            print(
                f"  {label}: wall {statistics.median(walls):.2f} s "
                f"({min(walls):.2f}-{max(walls):.2f}), CPU {statistics.median(cpus):.2f} s "
                f"({min(cpus):.2f}-{max(cpus):.2f}), {repeats} runs"
            )


def cases():
    import numpy as np

    from stridelab.analysis.poincare import RestrictedPoincareMap
    from stridelab.controllers.reference_gait import ReferenceGait

    gait = ReferenceGait.load()
    m1 = np.zeros(10)
    m1[5] = -2.0
    yield (
        "poincare: A_z of one M1 (7 map evaluations)",
        lambda: RestrictedPoincareMap(gait, m1=m1).linearize(),
        1,
    )
    yield ("poincare: the Fig. 5 scan end to end (13 points, 2 cores)", _scan_report, 0)
