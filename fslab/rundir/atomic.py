"""Directories written atomically, and nothing of the user's lost.

A directory is written into a hidden sibling ``.NAME.partial-HOST-PID-XXXX``
and moved into place with ``os.replace`` once complete, so an interrupted
write never leaves a folder that looks finished. A folder being replaced is
first renamed aside (``.NAME.old-HOST-PID``), so ``NAME`` is at every moment
the old complete folder or the new one. The hidden names carry the host and
the process id: a later write into the same place removes the ones whose
process is gone (a killed render or sweep) and says so; those of a process
still running, or of another host sharing the disk, are left alone.
"""

from __future__ import annotations

import errno
import os
import shutil
import socket
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = [
    "FILE_MODE",
    "atomic_dir",
    "atomic_file",
    "clean_stale",
    "make_parent",
    "new_partial",
    "process_alive",
    "replace_dir",
]


#: Mode of the files written atomically (``mkstemp`` would give 0600): ordinary results.
FILE_MODE = 0o644


def _host() -> str:
    return socket.gethostname().split(".")[0].replace("-", "_") or "host"


def process_alive(pid: int) -> bool:
    """Whether a process with this id runs on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def _owner(hidden_name: str, name: str) -> tuple[str, int] | None:
    """(host, pid) encoded in ``.NAME.partial-HOST-PID-XXXX`` / ``.NAME.old-HOST-PID``."""
    for kind in ("partial", "old"):
        prefix = f".{name}.{kind}-"
        if hidden_name.startswith(prefix):
            parts = hidden_name[len(prefix):].split("-")
            if len(parts) >= 2 and parts[1].isdigit():
                return parts[0], int(parts[1])
    return None


def clean_stale(final: Path) -> list[Path]:
    """Remove the hidden partial and set-aside copies of ``final`` left by dead processes.

    Returns
    -------
    list of Path
        What was removed (for the caller to report).
    """
    parent = final.parent
    if not parent.is_dir():
        return []
    removed = []
    host = _host()
    for entry in parent.iterdir():
        owner = _owner(entry.name, final.name)
        if owner is None or owner[0] != host or process_alive(owner[1]):
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)
        removed.append(entry)
    return removed


def make_parent(final: Path, flag: str = "-o") -> None:
    """Create ``final``'s parent folders, or say in one line why they cannot be.

    Raises
    ------
    ValueError
        When a parent is a file, or is not writable.
    """
    parent = final.parent
    for p in [parent, *parent.parents]:
        if p.exists() and not p.is_dir():
            raise ValueError(f"{flag} {str(final)!r}: {str(p)!r} is a file, not a folder")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{flag} {str(final)!r}: cannot create {str(parent)!r}: "
                         f"{exc.strerror or exc}") from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{flag} {str(final)!r}: folder {str(parent)!r} is not writable")


def new_partial(final: Path) -> Path:
    """A new hidden partial sibling of ``final`` (the parent must exist)."""
    prefix = f".{final.name}.partial-{_host()}-{os.getpid()}-"
    try:
        return Path(tempfile.mkdtemp(prefix=prefix, dir=final.parent))
    except OSError as exc:
        raise ValueError(f"cannot write in {str(final.parent)!r}: {exc.strerror or exc}") from None


def replace_dir(tmp: Path, final: Path) -> Path:
    """Move the finished directory ``tmp`` to ``final``, replacing the folder there.

    ``final`` must be absent or a folder (callers check what it holds first).
    """
    if final.is_dir() and not final.is_symlink():
        old = final.with_name(f".{final.name}.old-{_host()}-{os.getpid()}")
        os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
    elif final.exists() or final.is_symlink():
        raise ValueError(f"{str(final)!r} exists and is not a folder; not replaced")
    else:
        try:
            os.replace(tmp, final)
        except OSError as exc:
            if exc.errno in (errno.ENOTEMPTY, errno.EEXIST):  # appeared meanwhile
                raise ValueError(f"{str(final)!r} appeared while writing; not replaced") from None
            raise
    return final


@contextmanager
def atomic_dir(final: str | Path, *,
               report: Callable[[str], None] | None = None) -> Iterator[Path]:
    """Write a directory atomically: yields a hidden temporary sibling of ``final``.

    On normal exit it replaces ``final`` (:func:`replace_dir`); on an exception
    it is removed and ``final`` is untouched. Stale partial copies of
    ``final`` left by dead processes are removed first and named to ``report``.
    """
    target = Path(final)
    make_parent(target, flag="output")
    for stale in clean_stale(target):
        if report is not None:
            report(f"removed {stale}, left by an interrupted earlier run")
    tmp = new_partial(target)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    replace_dir(tmp, target)


@contextmanager
def atomic_file(final: str | Path, *,
                report: Callable[[str], None] | None = None) -> Iterator[Path]:
    """Write a file atomically: yields a hidden temporary sibling path of ``final``.

    The caller writes the temporary path (with any writer: text, Parquet, ...);
    on normal exit it gets mode :data:`FILE_MODE` and replaces ``final`` in one
    rename; on an exception it is removed. Stale partial copies of ``final``
    left by dead processes are removed first and named to ``report``.
    """
    target = Path(final)
    make_parent(target, flag="output")
    if target.is_dir():
        raise ValueError(f"{str(target)!r} is a folder, not a file; not replaced")
    for stale in clean_stale(target):
        if report is not None:
            report(f"removed {stale}, left by an interrupted earlier run")
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.partial-{_host()}-{os.getpid()}-",
                                dir=target.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise

