"""Markdown blocks kept between marker comments, so a generated table can live inside a
hand-written page."""

from __future__ import annotations

from pathlib import Path


def write_between_markers(path: Path, block: str, begin: str, end: str) -> None:
    """Replaces the text from `begin` to `end` in `path` with `block` (which holds both
    markers), or appends the block; the rest of the file is kept."""
    text = path.read_text() if path.is_file() else ""
    if begin in text and end in text:
        head, _, rest = text.partition(begin)
        _, _, tail = rest.partition(end)
        text = head + block + tail
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
