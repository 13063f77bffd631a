"""Result files that long computations append to as each result finishes and replay on rerun:
the locked, atomic line I/O they share, and `RecordFile` (a header, then records).

Every write of a record is one line, written whole (one ``write`` of the complete line,
looped only if the kernel takes part of it) and fsynced under an exclusive `flock` of the
file; readers take a shared lock, so two processes on one file never see or make a half
line, and nothing one appends is lost to the other. A line cut short by a kill (the only way
a last line can lack its newline) is dropped before the next record is written — unless it
is a complete JSON line, which then gets its newline — and its computation is redone.

A file that holds anything else (valid JSON that is not a record, text that is not JSON, a
file of another computation) is refused in one line (`InvalidInput`) before anything is
computed or written, and never modified.

`RecordFile`: the first line is a header, the settings the records were computed with. A
rerun with the same header gets the stored records back; a different header is refused
(another search's file), so results from other settings never mix.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import stat
from collections.abc import Callable, Hashable, Iterator, Mapping
from pathlib import Path
from typing import Any

from ..core.errors import InvalidInput


@contextlib.contextmanager
def locked(path: str | Path, exclusive: bool, create: bool = False) -> Iterator[int | None]:
    """An open descriptor of ``path`` under a shared or exclusive `flock`; None when the file
    does not exist and ``create`` is False. OS errors are one `InvalidInput`."""
    path = Path(path)
    flags = (os.O_RDWR | os.O_APPEND | (os.O_CREAT if create else 0)) if exclusive else os.O_RDONLY
    try:
        mode = os.stat(path).st_mode
    except OSError:
        mode = None  # absent (or unreachable): os.open below says which
    if mode is not None and not stat.S_ISREG(mode):  # a FIFO would block, /dev/zero not end
        raise InvalidInput(f"results file {path} is not a regular file; use another --out")
    try:
        if create:
            path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, flags, 0o644)
    except FileNotFoundError:
        if create:
            raise InvalidInput(f"cannot create results file {path}: no such directory") from None
        yield None
        return
    except OSError as e:
        raise InvalidInput(f"cannot open results file {path}: {e.strerror}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield fd
    except OSError as e:  # a full disk, an I/O error: what was written before is kept
        raise InvalidInput(f"cannot write results file {path}: {e.strerror}") from None
    finally:
        os.close(fd)  # releases the lock


def _read_all(fd: int) -> bytes:
    os.lseek(fd, 0, os.SEEK_SET)
    chunks = []
    while chunk := os.read(fd, 1 << 20):
        chunks.append(chunk)
    return b"".join(chunks)


def split_lines(data: bytes, path: Path, what: str) -> tuple[list[str], str | None]:
    """The complete lines of a file's bytes and its last line if that has no newline."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise InvalidInput(
            f"{path} is not a {what} file (not UTF-8 text); use another --out"
        ) from None
    lines = text.split("\n")
    tail = lines.pop()  # "" when the file ends with a newline
    return lines, (tail or None)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _heal_tail(fd: int) -> None:
    """Under the exclusive lock: a last line without its newline (a writer killed mid-write)
    is completed if it is whole JSON, dropped if it is the start of a record (``{...``),
    and otherwise left, the next record starting on a line of its own."""
    size = os.fstat(fd).st_size
    if not size:
        return
    os.lseek(fd, size - 1, os.SEEK_SET)
    if os.read(fd, 1) == b"\n":
        return
    data = _read_all(fd)  # only after a kill: the cut line is found and judged
    cut = data.rfind(b"\n") + 1
    tail = data[cut:]
    try:
        json.loads(tail)
        _write_all(fd, b"\n")
        return
    except (json.JSONDecodeError, UnicodeDecodeError):
        pass
    if tail.lstrip().startswith(b"{"):
        os.ftruncate(fd, cut)
    else:
        _write_all(fd, b"\n")


def append_line(path: str | Path, line: str) -> None:
    """Append one line (a JSON record, without its newline) whole, fsynced, under the
    file's exclusive lock (the file and its directory are created if missing)."""
    data = (line + "\n").encode()
    with locked(path, exclusive=True, create=True) as fd:
        _heal_tail(fd)
        _write_all(fd, data)
        os.fsync(fd)


def read_locked(path: str | Path, offset: int = 0) -> bytes | None:
    """The file from byte ``offset`` on, under a shared lock (no half line of a live
    writer); None if absent."""
    with locked(path, exclusive=False) as fd:
        if fd is None:
            return None
        if not offset:
            return _read_all(fd)
        os.lseek(fd, offset, os.SEEK_SET)
        chunks = []
        while chunk := os.read(fd, 1 << 20):
            chunks.append(chunk)
        return b"".join(chunks)


def check_writable(path: str | Path) -> None:
    """Create ``path`` (and its directory) if missing, or refuse it in one line, before any
    result is computed."""
    with locked(path, exclusive=True, create=True):
        pass


class RecordFile:
    """``RecordFile(path, header, key)``: ``open()`` returns the stored records by key
    (writing the header to a new file), ``append(rec)`` writes one record at once. ``key``
    maps a record to what identifies its computation. ``path`` None keeps nothing.
    ``fields``: entries every record must have, with their types (a record without them is
    refused). ``mismatch``: the message when the file's header differs (default: one naming
    ``what``)."""

    def __init__(
        self,
        path: str | Path | None,
        header: dict[str, Any],
        key: Callable[[dict[str, Any]], Hashable],
        what: str = "record",
        mismatch: str | None = None,
        fields: Mapping[str, type | tuple[type, ...]] | None = None,
    ) -> None:
        self.path = Path(path) if path else None
        # through JSON once, so that it compares equal to the header read back
        self.header = json.loads(json.dumps(header))
        self.key = key
        self.what = what
        self.mismatch = mismatch
        self.fields = dict(fields or {})
        self.stored: dict[Hashable, dict[str, Any]] = {}

    def _refuse(self, n: int, why: str) -> InvalidInput:
        noun = self.what if self.what.endswith("record") else f"{self.what} record"
        return InvalidInput(f"{self.path}:{n} holds no {noun} ({why}); use another --out")

    def open(self) -> dict[Hashable, dict[str, Any]]:
        if self.path is None:
            return self.stored
        head = json.dumps(self.header)
        with locked(self.path, exclusive=True, create=True) as fd:
            data = _read_all(fd)
            lines, tail = split_lines(data, self.path, self.what)
            recs = []
            for n, ln in enumerate(lines, 1):
                if not ln.strip():
                    continue
                try:
                    recs.append((n, json.loads(ln)))
                except json.JSONDecodeError:
                    raise self._refuse(n, "not JSON") from None
            if tail is not None:
                try:
                    recs.append((len(lines) + 1, json.loads(tail)))
                except json.JSONDecodeError:
                    # a record cut short by a stop (dropped and recomputed), or not ours
                    cut = head.startswith(tail) if not recs else tail.lstrip().startswith("{")
                    if not cut:
                        raise self._refuse(len(lines) + 1, "not JSON") from None
            if not recs:
                os.ftruncate(fd, 0)  # empty, or a header cut short
                _write_all(fd, (head + "\n").encode())
                os.fsync(fd)
                self._offset, self._lines = len(head) + 1, 1
                return self.stored
            if recs[0][1] != self.header:
                if self.mismatch is not None:
                    raise InvalidInput(f"{self.path} {self.mismatch}")
                raise InvalidInput(
                    f"{self.path} holds a {self.what} file with other "
                    f"settings (its first line differs from {head}); use "
                    "another --out or the same settings to resume it"
                )
            stored = {}
            for n, r in recs[1:]:
                stored[self._check(n, r)] = r
            _heal_tail(fd)
            self._offset, self._lines = os.fstat(fd).st_size, len(lines) + (tail is not None)
        self.stored = stored
        return self.stored

    def refresh(self) -> int:
        """Add the records that other processes appended since `open` (or the last refresh)
        to ``stored``, in place; returns how many."""
        if self.path is None or not hasattr(self, "_offset"):
            return 0
        data = read_locked(self.path, self._offset) or b""
        cut = data.rfind(b"\n") + 1  # whole lines only: a line being cut is not read
        lines, _ = split_lines(data[:cut], self.path, self.what)
        n_new = 0
        for n, ln in enumerate(lines, self._lines + 1):
            if not ln.strip():
                continue
            try:
                r = json.loads(ln)
            except json.JSONDecodeError:
                raise self._refuse(n, "not JSON") from None
            self.stored[self._check(n, r)] = r
            n_new += 1
        self._offset += cut
        self._lines += len(lines)
        return n_new

    def _check(self, n: int, r: Any) -> Hashable:
        if not isinstance(r, dict):
            raise self._refuse(n, f"a JSON {type(r).__name__}, not an object")
        for f, t in self.fields.items():
            v, types = r.get(f), (t if isinstance(t, tuple) else (t,))
            if not isinstance(v, types) or (isinstance(v, bool) and bool not in types):
                raise self._refuse(n, f"no {f!r} of type {' or '.join(x.__name__ for x in types)}")
        try:
            k = self.key(r)
            hash(k)
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as e:
            raise self._refuse(n, f"{type(e).__name__}: {e}") from None
        return k

    def append(self, rec: dict[str, Any]) -> None:
        self.stored[self.key(rec)] = rec
        if self.path is not None:
            append_line(self.path, json.dumps(rec))

    def __contains__(self, k: Hashable) -> bool:
        return k in self.stored


class Claims:
    """Which process computes which point, between processes sharing a results file: the
    directory ``<file>.claims`` holds one empty file per point being computed, and the
    process computing it holds an exclusive `flock` on that file. The kernel drops a lock
    when its process ends, kill -9 included, so a claim never outlives its process and
    needs no clean-up to be retaken. ``take(name)`` is True when this process now holds
    the claim (or did already), False when a live process holds it."""

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        self.dir = path.with_name(path.name + ".claims")
        self.held: dict[str, int] = {}
        try:
            self.dir.mkdir(exist_ok=True)
            self.usable = True
        except OSError:  # a directory we may not write in: no sharing, every point ours
            self.usable = False

    def take(self, name: str) -> bool:
        if not self.usable or name in self.held:
            return True
        try:
            fd = os.open(self.dir / name, os.O_CREAT | os.O_RDWR, 0o644)
        except OSError:
            return True  # the claims directory went away: computed here, at worst twice
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return False
        self.held[name] = fd
        return True

    def release(self, name: str) -> None:
        """Give the claim up (its point is recorded, or this process stops) and remove its
        file, so that the directory holds only the points being computed. Whoever opened the
        file before its removal finds the point recorded once it gets the lock."""
        fd = self.held.pop(name, None)
        if fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.dir / name)
            os.close(fd)

    def close(self) -> None:
        """Release every claim, remove the claim files no process holds (and the directory
        when it is empty). A process that opened a file just before its removal may compute
        that point too: twice, never not at all."""
        for name in list(self.held):
            self.release(name)
        if not self.usable:
            return
        try:
            names = os.listdir(self.dir)
        except OSError:
            return
        for name in names:
            try:
                fd = os.open(self.dir / name, os.O_RDWR)
            except OSError:
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                os.unlink(self.dir / name)
            except OSError:
                pass  # held by a live process
            finally:
                os.close(fd)
        with contextlib.suppress(OSError):
            self.dir.rmdir()
