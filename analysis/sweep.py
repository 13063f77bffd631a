"""One sweep runner for every scan, search and Monte Carlo study: independent points, a pure
evaluation function, Dask (`dask.distributed`) to run them, and a results file that keeps
every finished point.

A sweep is a list of *points* (plain JSON parameters) and a top-level function
``fn(point) -> dict`` (importable by the workers; local workers refuse a lambda or a nested
function in one line, before any starts). `run_sweep` evaluates the points that are
not yet in the results file and returns one record per point, in point order:

    {"key": "<hash>", "point": {...}, "result": {...}}      or
    {"key": "<hash>", "point": {...}, "error": "Type: message"}

* **Where**: ``jobs=1`` runs in this process (debugging, tests that need it). Otherwise, on
  this machine, ``jobs`` single-threaded worker processes (default one per core, numerical
  libraries held to one thread each; `_LocalPool`, forked from a `multiprocessing`
  forkserver that has imported ``fn``'s module once) compute the points one at a time, with
  no scheduler: a local Dask cluster cost 1.7-4 s to start and 0.5 s of CPU per point (the
  Fig. 5 scan, `benchmarks/bench_sweep.py`). ``scheduler="tcp://host:8786"`` runs the points
  on an existing Dask cluster instead — one started by ``dask scheduler`` / ``dask worker``
  by hand, or by `dask-jobqueue` on SLURM or PBS — with no code of ours; ``client`` reuses a
  Dask client (`sweep_client`, a local cluster with its dashboard when ``jobs`` > 1).
* **Resume**: each record is appended (one line, written whole and fsynced, under an
  exclusive `flock` so that two processes sharing a file never interleave or lose one;
  `analysis.records`) the moment its point finishes. A rerun reads the file and evaluates
  only the missing points. A line cut short by a kill is dropped and its point recomputed.
  A file that is not a sweep's results (JSON that is not a record, other text) is refused
  in one line before anything is computed, and left as it was.
* **Sharing**: processes running the same sweep on one results file share its points: a
  point is claimed (`records.Claims`, a lock the kernel drops when its process dies, kill
  -9 included) just before it is computed; a process skips points that another computes,
  and at the end waits for them to appear in the file, computing any whose process ended
  without finishing it. ``key`` is what decides the
  results (gait hash, robot, score version, ...): records made under another key are never
  reused.
* **Faults**: an evaluation that raises is recorded with its error and the sweep goes on; a
  worker that dies mid-point (kill -9) costs that point a retry on another worker (a new
  local worker takes its place; on Dask, the scheduler reschedules it), and after
  ``retries`` retries the point is recorded with a ``KilledWorker`` error; Ctrl-C stops the
  workers and keeps every finished point (`SweepInterrupted` says how many); a sweep killed
  -9 leaves no local worker computing (each ends the moment the sweep's process does).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import numbers
import os
import signal
import sys
import threading
import time
import types
from collections import Counter, deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..core.errors import InvalidInput, StridelabError

#: the record format; bump when it changes
SWEEP_VERSION = 1


class SweepInterrupted(StridelabError):
    """Ctrl-C during a sweep: the finished points are kept in its results file."""

    def __init__(self, done: int, total: int, out: Path | None) -> None:
        where = f" in {out}" if out is not None else " (no results file: they are lost)"
        super().__init__(f"sweep interrupted: {done} of {total} points finished, kept{where}")
        self.done, self.total, self.out = done, total, out


def canonical(obj: Any) -> str:
    """The one JSON spelling of a point or key (sorted keys, no spaces)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def key_hash(key: Any) -> str:
    return hashlib.sha256(
        canonical({"sweep_version": SWEEP_VERSION, "key": key}).encode()
    ).hexdigest()[:16]


#: how every record line begins (``json.dumps`` of ``{"key": ..., ...}``): a line cut short by
#: a kill is recognised by it
_RECORD_START = '{"key": "'


def read_records(path: Path) -> list[dict]:
    """The complete records of a results file (a line cut short by a kill is left out).
    A file holding anything else — JSON that is not a sweep record, text that is not JSON,
    another computation's record file — is refused in one line (`InvalidInput`)."""
    return _Follower(Path(path)).new(with_tail=True)


class _Follower:
    """Reads a results file as it grows: each `new()` returns the records completed since
    the last (the lines before the last newline; ``with_tail``: a last line without its
    newline too, if it is a whole record)."""

    def __init__(self, path: Path) -> None:
        self.path, self.offset, self.lines = path, 0, 0

    def new(self, with_tail: bool = False) -> list[dict]:
        from .records import read_locked, split_lines

        data = read_locked(self.path, self.offset)
        if data is None:
            return []
        lines, tail = split_lines(data, self.path, "sweep results")
        out = []
        for n, line in enumerate([*lines, *([tail] if tail and with_tail else [])], self.lines + 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                if line.startswith(_RECORD_START) or _RECORD_START.startswith(line):
                    continue  # a record cut short by a kill: its point is recomputed
                raise _not_a_record(self.path, n, "not JSON") from None
            why = _record_problem(rec)
            if why:
                raise _not_a_record(self.path, n, why)
            out.append(rec)
        self.offset += len(data) - len(tail.encode()) if tail else len(data)
        self.lines += len(lines)
        return out


def _record_problem(rec: Any) -> str | None:
    if not isinstance(rec, dict):
        return f"a JSON {type(rec).__name__}, not an object"
    if not isinstance(rec.get("key"), str) or "point" not in rec:
        return "no 'key' string and 'point'"
    if not (isinstance(rec.get("result"), dict) or isinstance(rec.get("error"), str)):
        return "neither a 'result' object nor an 'error'"
    return None


def _not_a_record(path: Path, n: int, why: str) -> InvalidInput:
    return InvalidInput(
        f"{path}:{n} is not a sweep record ({why}): not a results file of "
        "stridelab's sweeps; use another --out"
    )


def append_record(path: Path, rec: dict) -> None:
    """Append one record whole and fsynced, under the file's exclusive lock, so that
    processes sharing the file never interleave or lose one (`records.append_line`)."""
    from .records import append_line

    append_line(Path(path), json.dumps(rec))


def _call(fn: Callable[[dict], Any], point: dict) -> dict:
    """Evaluate one point; an exception becomes the record's error, and so does a
    ``sys.exit`` inside ``fn`` (it would end a worker, and the point would be retried as a
    dead worker's); Ctrl-C is not caught."""
    try:
        return {"result": fn(point)}
    except (Exception, SystemExit) as e:  # noqa: BLE001 - recorded, the sweep goes on
        return {"error": f"{type(e).__name__}: {e}"}


def run_sweep(
    fn: Callable[[dict], Any],
    points: Sequence[dict],
    *,
    out: str | Path | None = None,
    key: Any = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    retries: int = 1,
    progress: Callable[[int, int], None] | None = None,
    label: str = "sweep",
    client=None,
    on_record: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Evaluate ``fn`` at every point not yet in ``out`` (module docstring); returns one record
    per point, in point order. ``jobs``: local worker processes (default: every core; 1: in
    this process); ``scheduler``: the address of an existing Dask scheduler;
    ``client``: a Dask client to reuse (`sweep_client`), for studies made of many sweeps;
    ``retries``: how many times a point whose worker died is computed again;
    ``on_record(record)`` is called as each new point finishes."""
    check_jobs(jobs)
    pts = [json.loads(canonical(p)) for p in points]  # plain data, as it will be stored
    k = key_hash(key)
    path = Path(out) if out is not None else None
    done: dict[str, dict] = {}
    follow = claims = None
    if path is not None:
        from .records import Claims, check_writable

        check_writable(path)  # refused in one line before any point is computed
        follow = _Follower(path)
        for rec in follow.new(with_tail=True):
            if rec["key"] == k:
                done[canonical(rec["point"])] = rec
    todo = [p for p in dict.fromkeys(canonical(p) for p in pts) if p not in done]
    total = len(pts)
    finished = total - len(todo)
    if progress:
        progress(finished, total)
    if path is not None and todo:
        claims = Claims(path)

    def claim_name(point_c: str) -> str:
        return hashlib.sha1(f"{k}:{point_c}".encode()).hexdigest()[:24]

    def refresh() -> None:  # records that other processes on the file finished meanwhile
        nonlocal finished
        if follow is None:
            return
        for rec in follow.new():
            pc = canonical(rec["point"])
            if rec["key"] == k and pc not in done:
                done[pc] = rec
                if pc in todo_set:
                    finished += 1
                    if progress:
                        progress(finished, total)

    def mine(point_c: str) -> bool:
        """Claim a point not finished yet; False when another live process computes it."""
        if claims is None:
            return True
        if not claims.take(claim_name(point_c)):
            return False
        refresh()  # it may have been finished just before we got the claim
        if point_c in done:
            claims.release(claim_name(point_c))
            return False
        return True

    def keep(point_c: str, res: dict) -> None:
        nonlocal finished
        rec = {"key": k, "point": json.loads(point_c), **res}
        with _interrupt_deferred():  # the file, the count and on_record agree on Ctrl-C
            if path is not None:
                append_record(path, rec)
            if claims is not None:
                claims.release(claim_name(point_c))
            if point_c in done:  # computed here and elsewhere both (a claim race): kept once
                return
            done[point_c] = rec
            if on_record is not None:
                on_record(rec)
            finished += 1
            if progress:
                progress(finished, total)

    def in_process(pcs: list[str]) -> None:
        for pc in pcs:
            if pc not in done and mine(pc):  # claimed one at a time, just before computing
                keep(pc, _call(fn, json.loads(pc)))

    def on_dask(c) -> Callable[[list[str]], None]:
        def evaluate(pcs: list[str]) -> None:
            ours = [pc for pc in pcs if pc not in done and mine(pc)]
            if ours:
                _submit_all(c, fn, ours, keep, retries, label)

        return evaluate

    todo_set = set(todo)
    try:
        if todo and client is not None:
            _share(todo, on_dask(client), done, refresh, claims is not None)
        elif (
            todo
            and scheduler is None
            and (jobs == 1 or (jobs is None and (os.cpu_count() or 1) == 1))
        ):
            _share(todo, in_process, done, refresh, claims is not None)
        elif todo and scheduler is None:
            with _LocalPool(fn, jobs or os.cpu_count() or 1, label) as pool:

                def on_pool(pcs: list[str]) -> None:  # each claimed as it is sent
                    todo_here = [pc for pc in pcs if pc not in done]
                    if todo_here:
                        pool.run(todo_here, keep, retries, lambda pc: pc not in done and mine(pc))

                _share(todo, on_pool, done, refresh, claims is not None)
        elif todo:
            with sweep_client(jobs, scheduler, label) as c:
                _share(todo, on_dask(c), done, refresh, claims is not None)
    except KeyboardInterrupt:
        raise SweepInterrupted(finished, total, path) from None
    finally:
        if claims is not None:
            claims.close()
    return [done[canonical(p)] for p in pts]


#: how often a sweep looks for the points that another process on its file is computing
SHARE_POLL = 0.5  # s


def _share(
    todo: list[str],
    evaluate: Callable[[list[str]], None],
    done: dict,
    refresh: Callable[[], None],
    sharing: bool,
) -> None:
    """Evaluate the points of ``todo`` that no other process computes, then wait for those
    that others do: each is either found finished in the file or, when its process has
    ended without finishing it (its claim is free again), computed here."""
    evaluate(todo)
    if not sharing:  # no results file: every point was ours
        return
    while True:
        refresh()
        left = [pc for pc in todo if pc not in done]
        if not left:
            return
        evaluate(left)  # those whose claim is free again; the others are still computed
        if any(pc not in done for pc in left):
            time.sleep(SHARE_POLL)


def check_jobs(jobs: int | None) -> None:
    """``jobs``: None (every core) or an integer from 1 to 4 per core; more local workers
    than that only share the cores (and each holds its own engines in memory)."""
    top = 4 * (os.cpu_count() or 1)
    if jobs is not None and (
        isinstance(jobs, bool) or not isinstance(jobs, numbers.Integral) or not 1 <= jobs <= top
    ):
        raise InvalidInput(f"jobs must be an integer from 1 to {top} (4 per core), got {jobs!r}")


class sweep_client:  # noqa: N801 - used as a context manager, like open()
    """``with sweep_client(jobs, scheduler) as client:`` a Dask client on a new local cluster
    (``jobs`` single-threaded worker processes, default every core) or on the ``scheduler``
    at that address; None for ``jobs=1`` without a scheduler (run in this process)."""

    def __init__(
        self, jobs: int | None = None, scheduler: str | None = None, label: str = "sweep"
    ) -> None:
        if scheduler is None:
            check_jobs(jobs)
        self.jobs, self.scheduler, self.label = jobs, scheduler, label
        self.client = self.cluster = None

    def __enter__(self):
        import logging

        if self.scheduler is None and self.jobs == 1:
            return None
        try:
            from distributed import Client, LocalCluster
        except ImportError:  # pragma: no cover - a dependency of the package
            raise InvalidInput(
                "sweeps need dask.distributed (pip install 'dask[distributed]')"
            ) from None
        if self.scheduler is None:
            # workers are child processes: one thread each, their numerical libraries too
            for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
                os.environ[v] = "1"
            self.cluster = LocalCluster(
                n_workers=self.jobs or os.cpu_count() or 1,
                threads_per_worker=1,
                processes=True,
                dashboard_address="127.0.0.1:0",
                silence_logs=logging.ERROR,
            )
            self.client = Client(self.cluster)
            print(
                f"stridelab {self.label}: local Dask cluster, "
                f"{len(self.cluster.workers)} workers, dashboard "
                f"{self.client.dashboard_link}",
                file=sys.stderr,
            )
        else:
            try:
                self.client = Client(self.scheduler, timeout="10s")
            except (OSError, TimeoutError) as e:
                raise InvalidInput(
                    f"cannot reach the Dask scheduler at {self.scheduler!r}: {e}"
                ) from None
            print(
                f"stridelab {self.label}: Dask scheduler {self.scheduler}, dashboard "
                f"{self.client.dashboard_link}",
                file=sys.stderr,
            )
        return self.client

    def __exit__(self, *exc) -> None:
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()


#: numerical libraries in worker processes: one thread each (the workers are the parallelism)
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _exit_with_parent() -> None:
    """End this process the moment the sweep's process ends (a sweep killed -9 cannot stop
    its workers, and a worker's parent is the forkserver, not the sweep): multiprocessing's
    sentinel of the process that started this one, a pipe only that process holds open,
    which its exit closes (reaped or not; no pid to be reused)."""
    import multiprocessing as mp
    from multiprocessing.connection import wait

    parent = mp.parent_process()
    if parent is None:  # pragma: no cover - not started by multiprocessing
        return
    wait([parent.sentinel])
    os._exit(1)


def _pool_worker(conn, fn: Callable[[dict], Any]) -> None:
    """A local worker: evaluate each point received (its canonical JSON) and send back its
    record's ``result`` or ``error``; None or a closed pipe ends it, and so does the end of
    the sweep's process (`_exit_with_parent`, mid-point too)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it stops us
    threading.Thread(target=_exit_with_parent, daemon=True).start()
    conn.send("ready")  # started: the main module and fn's module imported
    while True:
        try:
            pc = conn.recv()
        except (EOFError, OSError):
            return
        if pc is None:
            return
        res = _call(fn, json.loads(pc))
        try:
            conn.send(res)
        except Exception as e:  # noqa: BLE001 - e.g. a result that does not pickle
            conn.send({"error": f"{type(e).__name__}: {e}"})


@contextlib.contextmanager
def _interrupt_deferred():
    """Hold Ctrl-C (SIGINT, blocked in the main thread where the system can) while a finished
    point is written and counted: it is raised right after, so that a record in the file is
    always one the interruption's count and ``on_record`` have seen."""
    block = hasattr(signal, "pthread_sigmask") and (
        threading.current_thread() is threading.main_thread()
    )
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT}) if block else None
    try:
        yield
    finally:
        if block:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _received(conn) -> Any:
    """What a worker sent on ``conn`` (its "ready", or a record's ``result`` or ``error``)
    if something is waiting there, else None (nothing sent, or the pipe closed: the worker
    ended)."""
    try:
        return conn.recv() if conn.poll() else None
    except (EOFError, OSError):
        return None


def _death(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


#: (label, workers) of the pools this process has announced on stderr
_ANNOUNCED: set[tuple[str, int]] = set()


class _LocalPool:
    """``with _LocalPool(fn, n, label) as pool: pool.run(points, keep, retries)``: up to ``n``
    worker processes of this machine, each computing one point at a time; the records are
    kept (``keep``) here, in the parent, as each point finishes. The workers are forked from a
    `multiprocessing` forkserver (spawned where there is none) that has imported ``fn``'s
    module and the main module once, so that a worker starts in milliseconds and no
    thread of this process is forked. A worker that dies mid-point is replaced and its point
    computed again, ``retries`` times at most, then recorded as a ``KilledWorker`` error.
    Leaving the block (Ctrl-C included) ends the workers."""

    def __init__(self, fn: Callable[[dict], Any], n: int, label: str) -> None:
        import multiprocessing as mp

        # the workers get a function by reference (its module and name): a lambda or a
        # nested function has none (other callables, partials and instances, go by value)
        name = getattr(fn, "__qualname__", "")
        if isinstance(fn, types.FunctionType) and ("<lambda>" in name or "<locals>" in name):
            raise InvalidInput(
                f"stridelab {label}: fn {name!r} cannot be sent to worker processes; valid: "
                "a function defined at the top level of an importable module, or jobs=1 "
                "(this process), or a Dask client"
            )
        self.fn, self.n, self.label = fn, n, label
        if "forkserver" in mp.get_all_start_methods():
            self.ctx = mp.get_context("forkserver")
            # only read when the forkserver starts (the first pool of this process)
            self.ctx.set_forkserver_preload(["__main__", fn.__module__])
        else:  # pragma: no cover - Windows
            self.ctx = mp.get_context("spawn")
        self.workers: list = []  # (process, connection)

    def __enter__(self) -> _LocalPool:
        return self

    def _start(self):
        for v in _THREAD_VARS:  # inherited by the forkserver when it starts, so by the workers
            os.environ[v] = "1"
        mine, theirs = self.ctx.Pipe()
        p = self.ctx.Process(
            target=_pool_worker,
            args=(theirs, self.fn),
            daemon=True,
            name=f"{self.label}-worker",
        )
        p.start()
        theirs.close()  # the worker holds its end: its death is an EOF here
        w = (p, mine)
        self.workers.append(w)
        return w

    def _ready(self, w) -> None:
        """Wait for a new worker's "ready"; one that ends first did not start at all."""
        from multiprocessing.connection import wait

        p, conn = w
        wait([conn, p.sentinel])
        if _received(conn) == "ready":
            return
        p.join()
        raise StridelabError(
            f"stridelab {self.label}: a worker process ended as it started "
            f"({_death(p.exitcode)}; its error is above): a script that runs a sweep needs "
            'its code under `if __name__ == "__main__":`, and fn must be importable'
        )

    def _drop(self, w) -> None:
        """Forget a worker that has ended (its process joined, its pipe closed)."""
        w[0].join()
        w[1].close()
        self.workers.remove(w)

    def _fresh(self):
        w = self._start()
        self._ready(w)
        return w

    def run(
        self,
        todo: list[str],
        keep: Callable[[str, dict], None],
        retries: int,
        take: Callable[[str], bool] = lambda pc: True,
    ) -> None:
        """Compute ``todo``'s points; ``take(pc)`` is asked just before a point is sent to a
        worker (False: another process computes it, or has: skipped), so that processes
        sharing a results file claim points one at a time, as they are computed."""
        from multiprocessing.connection import wait

        queue = deque((pc, False) for pc in todo)  # (point, taken already)
        deaths: Counter = Counter()
        first = not self.workers
        for _ in range(min(self.n, len(queue)) - len(self.workers)):  # top up to the work
            self._fresh()
        said = (self.label, len(self.workers))
        if first and said not in _ANNOUNCED:  # once per process (m1-search: per generation)
            _ANNOUNCED.add(said)
            print(
                f"stridelab {self.label}: {len(self.workers)} local worker processes",
                file=sys.stderr,
            )
        idle = list(self.workers)
        busy: dict = {}  # connection -> (worker, point)
        try:
            while queue or busy:
                while queue and idle:
                    pc, taken = queue.popleft()
                    if not (taken or take(pc)):
                        continue
                    w = idle.pop()
                    try:
                        w[1].send(pc)
                    except OSError:  # it died while idle: the point was not started
                        self._drop(w)
                        queue.appendleft((pc, True))
                        idle.append(self._fresh())
                        continue
                    busy[w[1]] = (w, pc)
                if not busy:
                    continue
                ready = set(wait([*busy, *(w[0].sentinel for w, _ in busy.values())]))
                for conn, (w, pc) in list(busy.items()):
                    if conn not in ready and w[0].sentinel not in ready:
                        continue
                    res = _received(conn)  # its result (sent, perhaps, just before it ended)
                    del busy[conn]
                    if res is not None:
                        keep(pc, res)
                        if w[0].is_alive():
                            idle.append(w)
                            continue
                        self._drop(w)  # it sent its result, then ended
                    else:  # EOF: it died computing the point
                        self._drop(w)
                        deaths[pc] += 1
                        if deaths[pc] <= retries:
                            queue.appendleft((pc, True))
                        else:
                            keep(
                                pc,
                                {
                                    "error": f"KilledWorker: the worker process computing this "
                                    f"point died {deaths[pc]} times ({_death(w[0].exitcode)})"
                                },
                            )
                    if queue:
                        idle.append(self._fresh())
        except KeyboardInterrupt:  # keep what the workers have already sent
            for conn, (_, pc) in busy.items():
                res = _received(conn)
                if res is not None:
                    keep(pc, res)
            raise

    def __exit__(self, *exc) -> None:
        interrupted = exc[0] is not None
        for p, conn in self.workers:
            with contextlib.suppress(OSError):  # a worker that has ended already: joined below
                if interrupted:
                    p.terminate()
                else:
                    conn.send(None)
        for p, conn in self.workers:
            p.join(timeout=5.0)
            if p.is_alive():
                p.kill()
                p.join()
            conn.close()
        self.workers = []


def _submit_all(client, fn, todo: list[str], keep, retries: int, label: str) -> None:
    from distributed import as_completed

    futures = {}
    try:
        for pc in todo:
            f = client.submit(
                _call,
                fn,
                json.loads(pc),
                pure=False,
                retries=retries,
                key=f"{label.replace(' ', '-')}-"
                f"{hashlib.sha1(pc.encode()).hexdigest()[:12]}-"
                f"{time.monotonic_ns()}",
            )
            futures[f] = pc
        for f in as_completed(futures):
            pc = futures.pop(f)
            try:
                res = f.result()
            except Exception as e:  # noqa: BLE001 - e.g. KilledWorker after its retries
                res = {"error": f"{type(e).__name__}: {e}"}
            keep(pc, res)
    finally:
        for f in futures:  # what was not finished (Ctrl-C, an error in keep)
            f.cancel()


def progress_bar(label: str, total: int):
    """A rich progress bar (points done / total, ETA) on stderr, or None when stderr is not a
    terminal; returns ``(callback, stop)``."""
    if not sys.stderr.isatty():
        return None, lambda: None
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    bar = Progress(
        TextColumn(label),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    )
    task = bar.add_task(label, total=total)
    bar.start()

    def update(done: int, total_: int) -> None:
        bar.update(task, completed=done, total=total_)

    return update, bar.stop
