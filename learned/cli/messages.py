"""How the commands report an error: one line, whatever newlines the message holds, and the
exit code of its kind (perception.errors.UserError: 2; a fault of the machine: 1)."""

from __future__ import annotations

import sys
from collections.abc import Callable

from perception.errors import UserError


def one_line(error: BaseException) -> str:
    return " ".join(str(error).split())


def run_command(name: str, body: Callable[[], int | None], faults: tuple[type[BaseException], ...] = (OSError,)) -> int:
    """Runs a command's body and maps what users can cause to one line on stderr: a UserError
    exits 2, one of `faults` (OSError: a disk or file the machine refuses) exits 1. The body's
    return value is the exit code (None: 0). Anything else is a bug and keeps its traceback."""
    try:
        code = body()
    except UserError as error:
        print(f"{name}: error: {one_line(error)}", file=sys.stderr)
        return 2
    except faults as error:
        print(f"{name}: error: {one_line(error)}", file=sys.stderr)
        return 1
    return 0 if code is None else code
