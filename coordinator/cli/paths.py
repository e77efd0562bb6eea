"""Checks that the command lines make on output paths before the long work starts."""

from __future__ import annotations

from pathlib import Path


def unwritable(path: Path, flag: str, make_parent: bool = False) -> str | None:
    """Why ``path`` (given as ``flag``) cannot be written, or None when it can.

    Opens the file for appending (creating it, and with ``make_parent`` its
    directory, as the later write would) and removes it again if it was not there.
    """
    if path.is_dir():
        return f"{flag} {path} is a directory; give a file name"
    if not make_parent and not path.parent.is_dir():
        return f"{flag} {path}: no such directory {path.parent}"
    existed = path.exists()
    try:
        if make_parent:
            path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "ab"):
            pass
    except OSError as exc:
        return f"{flag} {path}: cannot write it ({exc.strerror})"
    if not existed:
        path.unlink()
    return None
