"""Files as training writes and reads them: atomic writes, and bounded reads of records.

A run folder may come from someone else: what is read back from it is a plain file (not a
link, FIFO or device) of bounded size, so a hostile folder cannot hang a reader or exhaust its
memory.
"""

from __future__ import annotations

import errno
import io
import json
import os
import re
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import pandas as pd

# The most a text record (config.json, eval.csv, RNG states, abandoned.json) may weigh: far
# above any real one (the RNG states of 20 envs are about 0.2 MB), far below a memory's worth.
MAX_RECORD_BYTES = 64 * 2**20


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` once written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # mkstemp creates the name exclusively: a planted symlink cannot redirect the write. The
    # writer's PID in the name tells a live write from a killed one's leftover (``stale``).
    handle, name = tempfile.mkstemp(
        prefix=f".{path.stem}.{os.getpid()}.", suffix=f".tmp{path.suffix}", dir=path.parent
    )
    os.close(handle)
    tmp = Path(name)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 would hide the file from everyone else
    try:
        yield tmp
        with open(tmp, "rb") as written:
            os.fsync(written.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


TEMPORARY = ".*.tmp*"  # the names atomic_path writes to before renaming
_WRITER = re.compile(r"\.(\d+)\.[^.]+\.tmp")  # .STEM.PID.RANDOM.tmpSUFFIX


def stale(path: Path) -> bool:
    """Whether ``path`` is a temporary file of ``atomic_path`` whose writer is gone (killed):
    one of a live process's (another ``evaluate --export`` into the folder) is not."""
    if not path.is_file() or path.is_symlink() or not path.match(TEMPORARY):
        return False
    found = _WRITER.search(path.name)
    if found is None:
        return True  # no writer named: a leftover
    try:
        os.kill(int(found.group(1)), 0)
    except ProcessLookupError:
        return True
    except (PermissionError, OverflowError):  # another user's live process; not a PID
        return False
    return False


def _umask() -> int:
    """The process's umask (reading it means setting it: put it straight back)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def check_plain_file(path: Path, limit: int) -> None:
    """Raise a ValueError naming ``path`` unless it is a plain file (not a link, FIFO or
    device) of at most ``limit`` bytes (a missing file is FileNotFoundError)."""
    _check_plain(path, os.lstat(path), limit)


def _check_plain(path: Path, info: os.stat_result, limit: int) -> None:
    """``check_plain_file``'s checks on ``path``'s ``info`` (from lstat, or fstat once open)."""
    if not stat.S_ISREG(info.st_mode):
        raise ValueError(f"{path} is not a plain file (a link, FIFO or device): not read")
    if info.st_size > limit:
        raise ValueError(f"{path} has {info.st_size:,} B, more than it may ({limit:,} B)")


def read_record(path: Path, limit: int = MAX_RECORD_BYTES) -> str:
    """The text of ``path`` if it is a plain file of at most ``limit`` bytes; else a
    ValueError that names it (a missing file is FileNotFoundError). The file is opened without
    following a link and without blocking, then checked: one swapped for a FIFO in between
    cannot hang the read."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError as error:
        if error.errno == errno.ELOOP:  # a link: refused as check_plain_file refuses it
            check_plain_file(path, limit)
        raise
    with os.fdopen(fd, "rb") as f:
        _check_plain(path, os.fstat(fd), limit)
        data = f.read(limit + 1)  # (it may have grown since)
    if len(data) > limit:
        raise ValueError(f"{path} has more than the {limit:,} bytes a record may")
    try:
        return data.decode()
    except UnicodeDecodeError as error:
        raise ValueError(f"{path} is not text: {error}") from error


def read_json(path: Path) -> Any:
    """The JSON of the record ``path`` (``read_record``); a ValueError names the file if it is
    not JSON, or nested too deeply to parse (Python's recursion limit)."""
    text = read_record(path)
    try:
        return json.loads(text)
    except (json.JSONDecodeError, RecursionError) as error:
        raise ValueError(f"{path} is not readable JSON: {type(error).__name__}: {error}") from None


def read_table(path: Path) -> pd.DataFrame:
    """The CSV record ``path`` (``read_record``) as a table; a ValueError if it is not CSV."""
    import pandas as pd  # here: most importers of this module (configs, run folders) need none

    text = read_record(path)
    try:
        return pd.read_csv(io.StringIO(text))
    except ValueError as error:  # pandas' ParserError and EmptyDataError are ValueErrors
        raise ValueError(f"{path} is not a readable CSV table: {error}") from None


def earlier_rows(
    path: Path, by: tuple[str, ...], columns: tuple[str, ...]
) -> dict[tuple[str, ...], dict]:
    """The rows of an earlier CSV table that a rerun may keep, by their values of ``by`` as text
    (a column of numbers reads back as numbers); none if the file is missing, unreadable, or
    lacks one of ``by`` and ``columns``."""
    try:
        table = read_table(path)
    except (OSError, ValueError):
        return {}
    if not {*by, *columns} <= set(table.columns):
        return {}
    return {tuple(str(row[key]) for key in by): row for row in table.to_dict("records")}


def made_with(row: dict, settings: dict) -> bool:
    """Whether a table's row was made with ``settings`` (compared as text, as a CSV holds them)."""
    return all(str(row[key]) == str(value) for key, value in settings.items())
