"""Run every benchmark and print median, min and max per case.

Usage: ``python -m benchmarks.run [-k SUBSTRING] [--repeat N] [--profile]`` from the
repository root (``./run bench ...``); ``--profile`` prints each case's cProfile table instead
of its times (the same cases, so a profile is reproducible by its label).

Each ``benchmarks/bench_*.py`` module defines ``cases()`` yielding ``(label, fn, number)``:
``fn()`` is timed ``number`` times per repeat and the per-call time is reported
(``number = 0``: a report, run once untimed, that prints its own figures). Set-up
happens in ``cases()`` and is not timed. A module whose engine is missing reports the error
and the others still run.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _fmt(s: float) -> str:
    for unit, f in (("s", 1.0), ("ms", 1e3), ("us", 1e6)):
        if s * f >= 1.0 or unit == "us":
            return f"{s * f:9.3f} {unit}"
    return f"{s:.3g} s"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-k", default="", help="run only cases whose label contains this")
    ap.add_argument("--repeat", type=int, default=7, help="repeats per case (default 7)")
    ap.add_argument(
        "--profile",
        action="store_true",
        help="run each selected case once under cProfile and print its 15 most "
        "expensive functions (own time) instead of timing it",
    )
    args = ap.parse_args(argv)
    here = Path(__file__).parent
    failed = 0
    print(f"{'case':60s} {'median':>12s} {'min':>12s} {'max':>12s}")
    for info in sorted(pkgutil.iter_modules([str(here)]), key=lambda m: m.name):
        if not info.name.startswith("bench_"):
            continue
        try:
            mod = importlib.import_module(f"benchmarks.{info.name}")
            cases = list(mod.cases())
        except Exception as e:  # noqa: BLE001 - report and go on
            print(f"{info.name}: could not set up: {type(e).__name__}: {e}")
            failed += 1
            continue
        for label, fn, number in cases:
            if args.k not in label:
                continue
            try:
                if args.profile:
                    _profile(label, fn, max(number, 1))
                elif number == 0:  # a report: runs once and prints its own figures
                    print(label)
                    sys.stdout.flush()
                    fn()
                else:
                    fn()  # warm-up (JIT, caches)
                    times = []
                    for _ in range(args.repeat):
                        t0 = time.perf_counter()
                        for _ in range(number):
                            fn()
                        times.append((time.perf_counter() - t0) / number)
                    print(
                        f"{label:60s} {_fmt(statistics.median(times))} "
                        f"{_fmt(min(times))} {_fmt(max(times))}"
                    )
            except Exception as e:  # noqa: BLE001 - report and go on
                print(f"{label}: failed: {type(e).__name__}: {e}")
                failed += 1
            sys.stdout.flush()
    return 1 if failed else 0


def _profile(label: str, fn, number: int) -> None:
    """``fn`` run ``number`` times under cProfile; the top of the own-time table."""
    import cProfile
    import io
    import pstats

    fn()  # warm-up, as when timed
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(number):
        fn()
    prof.disable()
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(15)
    print(f"{label} (cProfile, {number} calls)")
    print("\n".join("    " + line for line in out.getvalue().strip().splitlines()))


if __name__ == "__main__":
    raise SystemExit(main())
