"""A JSON-lines record file that a long computation appends to as each result finishes and
replays on rerun (the resume logic of `analysis.m1_search.search`, generalised).

The first line is a header: the settings the records were computed with. A rerun with the
same header gets the stored records back; a different header is refused (another search's
file), so results from other settings never mix. A last line cut short by a stop is dropped
and recomputed; the file is rewritten without it, so appended records start on their own line.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Hashable
from pathlib import Path
from typing import Any

from ..core.errors import InvalidInput


class RecordFile:
    """``RecordFile(path, header, key)``: ``open()`` returns the stored records by key
    (writing the header to a new file), ``append(rec)`` writes one record at once. ``key``
    maps a record to what identifies its computation. ``path`` None keeps nothing.
    ``mismatch``: the message when the file's header differs (default: one naming ``what``)."""

    def __init__(self, path: str | Path | None, header: dict[str, Any],
                 key: Callable[[dict[str, Any]], Hashable], what: str = "record",
                 mismatch: str | None = None) -> None:
        self.path = Path(path) if path else None
        # through JSON once, so that it compares equal to the header read back
        self.header = json.loads(json.dumps(header))
        self.key = key
        self.what = what
        self.mismatch = mismatch
        self.stored: dict[Hashable, dict[str, Any]] = {}

    def open(self) -> dict[Hashable, dict[str, Any]]:
        if self.path is None:
            return self.stored
        lines = self.path.read_text().splitlines() if self.path.exists() else []
        recs = []
        for n, ln in enumerate(lines):
            if not ln.strip():
                continue
            try:
                recs.append(json.loads(ln))
            except json.JSONDecodeError:
                if n == len(lines) - 1:  # a record cut short by a stop: recomputed
                    break
                raise InvalidInput(f"{self.path}:{n + 1} is not a JSON record") from None
        if not recs:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.write_text(json.dumps(self.header) + "\n")
            return self.stored
        if recs[0] != self.header:
            if self.mismatch is not None:
                raise InvalidInput(f"{self.path} {self.mismatch}")
            raise InvalidInput(f"{self.path} holds a {self.what} file with other settings "
                               f"(its first line differs from {json.dumps(self.header)}); use "
                               "another --out or the same settings to resume it")
        self.stored = {self.key(r): r for r in recs[1:]}
        self.path.write_text("".join(json.dumps(r) + "\n" for r in recs))
        return self.stored

    def append(self, rec: dict[str, Any]) -> None:
        self.stored[self.key(rec)] = rec
        if self.path is not None:
            with self.path.open("a") as f:
                f.write(json.dumps(rec) + "\n")

    def __contains__(self, k: Hashable) -> bool:
        return k in self.stored
