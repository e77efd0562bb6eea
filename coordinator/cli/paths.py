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


VIRTUAL_FS = frozenset({
    "proc", "sysfs", "devtmpfs", "devpts", "cgroup", "cgroup2", "debugfs", "tracefs",
    "securityfs", "pstore", "bpf", "configfs", "fusectl", "mqueue", "efivarfs",
    "binfmt_misc", "autofs", "hugetlbfs", "rpc_pipefs", "nsfs", "selinuxfs"})
"""File systems that hold no files of ours: the kernel's views (what /proc, /sys and
/dev are)."""


def virtual_fs(path: Path) -> str | None:
    """'MOUNT is a virtual file system (TYPE)' when `path` would land on one, else None
    (also where the mount table cannot be read)."""
    try:
        with open("/proc/self/mounts", encoding="utf-8") as f:
            mounts = [line.split()[1:3] for line in f if len(line.split()) >= 3]
    except OSError:
        return None
    target = path.absolute().resolve()
    best: tuple[Path, str] | None = None
    for point, fstype in mounts:
        mp = Path(point.replace("\\040", " "))
        if (target == mp or mp in target.parents) and \
                (best is None or len(mp.parts) > len(best[0].parts)):
            best = (mp, fstype)
    if best is None or best[1] not in VIRTUAL_FS:
        return None
    return f"{best[0]} is a virtual file system ({best[1]}), not storage"
