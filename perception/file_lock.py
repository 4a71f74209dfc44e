"""One writer at a time: an advisory lock on a file (flock), holding the pid of the process
that holds it, so that a second process is refused with a message naming the first instead
of writing over it. The kernel drops the lock when its process ends, so a lock file left by a
process that died holds nothing. It lives in perception, beside UserError, so that every
package can use it (make-demos' output, a training run's directory)."""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Callable
from pathlib import Path
from typing import IO

from perception.errors import UserError


def try_lock(path: Path) -> tuple[IO | None, str | None]:
    """(the open, locked file, None), or (None, the holder's pid as written) while another
    process holds it. A lock taken on a file that was removed or replaced meanwhile (its
    holder finished) is not the path's: the current file is tried instead."""
    while True:
        handle = open(path, "a+")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "unknown"
            handle.close()
            return None, holder
        try:
            same = os.fstat(handle.fileno()).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return handle, None
        handle.close()


def is_locked(path: Path) -> bool:
    """Whether another process holds the lock on `path` now."""
    if not Path(path).is_file():
        return False
    handle, _ = try_lock(Path(path))
    if handle is None:
        return True
    handle.close()
    return False


@contextlib.contextmanager
def held_lock(path: Path, busy: Callable[[str], str], remove: Callable[[], bool] = lambda: True):
    """Holds the lock on `path` for the block with this process's pid in it, or raises
    UserError(busy(holder's pid)). On leaving, the pid is cleared and the file removed when
    `remove()` says so."""
    handle, holder = try_lock(Path(path))
    if handle is None:
        raise UserError(busy(holder))
    with handle:
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()}\n")
        handle.flush()
        try:
            yield
        finally:
            handle.truncate(0)
            if remove():
                with contextlib.suppress(FileNotFoundError):
                    Path(path).unlink()
