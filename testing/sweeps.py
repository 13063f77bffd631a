"""Evaluation functions for exercising `analysis.sweep` (tests, the sweep benchmark): plain
top-level functions, importable by Dask's worker processes."""

from __future__ import annotations

import os
import time
from pathlib import Path


def square(point: dict) -> dict:
    """``{"x": v}`` -> ``{"y": v²}`` (Dask's own overhead per point, in the benchmark)."""
    return {"y": float(point["x"]) ** 2}


def busy(point: dict) -> dict:
    """Burn ``point["seconds"]`` of this thread's CPU (a stand-in for one simulation; a Dask
    worker's other threads would advance a process clock) and return x²."""
    t0, spins = time.thread_time(), 0
    while time.thread_time() - t0 < float(point.get("seconds", 0.1)):
        spins += 1
    return {"y": float(point["x"]) ** 2}


def fail_on(point: dict) -> dict:
    """Raise for ``point["x"] == point["bad"]``, else x² (an evaluation that raises)."""
    if point["x"] == point.get("bad"):
        raise ValueError(f"bad point x={point['x']}")
    return {"y": float(point["x"]) ** 2}


def exit_on(point: dict) -> dict:
    """``sys.exit(3)`` for ``point["x"] == point["bad"]``, else x² (an evaluation that exits)."""
    if point["x"] == point.get("bad"):
        raise SystemExit(3)
    return {"y": float(point["x"]) ** 2}


def die_once(point: dict) -> dict:
    """The first evaluation of ``point["x"] == point["victim"]`` kills its own process (as
    kill -9 would); ``point["marker"]`` is the file that remembers it happened."""
    if point["x"] == point.get("victim"):
        marker = Path(point["marker"])
        if not marker.exists():
            marker.write_text("killed")
            os.kill(os.getpid(), 9)
    time.sleep(0.05)
    return {"y": float(point["x"]) ** 2, "pid": os.getpid()}


def waits(point: dict) -> dict:
    """Wait ``point["seconds"]`` of wall time (a point that takes time without taking a
    core: processes sharing a results file overlap however loaded the machine is) and
    return x² and the process that computed it."""
    time.sleep(float(point.get("seconds", 0.1)))
    return {"y": float(point["x"]) ** 2, "pid": os.getpid()}
