"""How the commands report an error: one line, whatever newlines the message holds."""

from __future__ import annotations


def one_line(error: BaseException) -> str:
    return " ".join(str(error).split())
