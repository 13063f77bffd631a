"""Reading the user's files safely: a path that is not a regular file (a directory, a device
such as /dev/zero, a FIFO) or is larger than a text input can be is refused in one line
before anything is read, since reading one would block, or never end."""

from __future__ import annotations

import stat
from pathlib import Path

from .errors import InvalidInput

#: the most a text input (robot parameters, a reference gait, a run spec) may hold: 1 MiB,
#: a hundred times the shipped gait file
MAX_TEXT_FILE = 1 << 20


def check_regular_file(path: str | Path, what: str, max_bytes: int | None = None) -> Path:
    """``path`` as a `Path` if it is a regular file (of at most ``max_bytes``), else one
    `InvalidInput` naming ``what``; a missing file raises FileNotFoundError for the caller's
    own message."""
    p = Path(path)
    st = p.stat()
    if not stat.S_ISREG(st.st_mode):
        raise InvalidInput(f"{what} {p} is not a regular file")
    if max_bytes is not None and st.st_size > max_bytes:
        raise InvalidInput(f"{what} {p} is {st.st_size} bytes; at most {max_bytes} are read")
    return p


def read_small_file(path: str | Path, what: str, max_bytes: int = MAX_TEXT_FILE) -> str:
    """The text of a regular file of at most ``max_bytes`` (`check_regular_file`)."""
    return check_regular_file(path, what, max_bytes).read_text()


def read_small_bytes(path: str | Path, what: str, max_bytes: int = MAX_TEXT_FILE) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (`check_regular_file`)."""
    return check_regular_file(path, what, max_bytes).read_bytes()
