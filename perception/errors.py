"""The one exception every package raises for a mistake its user made (an option out of range,
a file that cannot be used, a checkpoint that is corrupt): the command-line entry points print
its message as one line and exit 2. Any other exception is a fault of the code and keeps its
traceback. It lives in perception, the package every other imports, so that all can raise it."""

from __future__ import annotations


class UserError(ValueError):
    """Input that cannot be used; the message names the option, file or field and what is allowed."""
