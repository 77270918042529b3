"""Directories written atomically, and nothing of the user's lost.

A directory is written into a hidden sibling ``.NAME.partial-HOST-PID-XXXX``
and moved into place with ``os.replace`` once complete, so an interrupted
write never leaves a folder that looks finished. A folder being replaced is
first renamed aside (``.NAME.old-HOST-PID``), so ``NAME`` is at every moment
the old complete folder or the new one. The hidden names carry the host and
the process id: a later write into the same place removes the ones whose
process is gone (a killed render or sweep) and says so; those of a process
still running, or of another host sharing the disk, are left alone.

Folders and files get the modes the umask gives any new folder or file
(``0777 & ~umask``, ``0666 & ~umask``), though ``tempfile`` creates them 0700
and 0600. A folder that cannot be written (read-only, immutable) is one line
naming it, before any work when :func:`make_parent` is called first.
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
    "atomic_dir",
    "atomic_file",
    "check_target",
    "check_writable",
    "clean_stale",
    "dir_mode",
    "file_mode",
    "make_folder",
    "make_parent",
    "new_partial",
    "process_alive",
    "replace_dir",
]


def _umask() -> int:
    """The process's umask (read from ``/proc`` where it can be, else set and restored)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def dir_mode() -> int:
    """The mode the umask gives a new folder: ``0o777 & ~umask``."""
    return 0o777 & ~_umask()


def file_mode() -> int:
    """The mode the umask gives a new file: ``0o666 & ~umask``."""
    return 0o666 & ~_umask()


def _cannot(what: str, path: Path, exc: OSError) -> ValueError:
    return ValueError(f"cannot {what} {str(path)!r}: {exc.strerror or exc}")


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
        When a parent is a file, or is not writable, or ``final`` is an existing
        folder that cannot be written (:func:`check_writable`).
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
    check_writable(parent, flag, final)
    if final.is_dir() and not final.is_symlink():
        check_writable(final, flag, final)


def check_target(final: Path, flag: str = "output") -> None:
    """Say in one line, before any work and creating nothing, why ``final`` cannot be written.

    Checks what :func:`make_parent` would find: no parent is a file, the nearest
    existing parent can be written in, and so can ``final`` if it is a folder.

    Raises
    ------
    ValueError
        As :func:`make_parent` and :func:`check_writable`.
    """
    parent = final.parent
    for p in [parent, *parent.parents]:
        if p.exists() and not p.is_dir():
            raise ValueError(f"{flag} {str(final)!r}: {str(p)!r} is a file, not a folder")
    nearest = next((p for p in [parent, *parent.parents] if p.is_dir()), None)
    if nearest is not None:
        check_writable(nearest, flag, final)
    if final.is_dir() and not final.is_symlink():
        check_writable(final, flag, final)


def make_folder(folder: Path, flag: str = "--out") -> None:
    """Create ``folder`` (and its parents) to write in, or say in one line why it cannot be.

    Raises
    ------
    ValueError
        ``"FLAG 'FOLDER': cannot create 'FOLDER': REASON"``, or it cannot be written
        (:func:`check_writable`).
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ValueError(f"{flag} {str(folder)!r} is a file, not a folder") from None
    except OSError as exc:
        raise ValueError(f"{flag} {str(folder)!r}: cannot create {str(folder)!r}: "
                         f"{exc.strerror or exc}") from None
    check_writable(folder, flag)


def check_writable(folder: Path, flag: str = "-o", final: Path | None = None) -> None:
    """Refuse, in one line, a folder in which nothing can be created.

    ``os.access`` does not tell (root passes it; an immutable folder refuses even
    root), so a hidden file is created in ``folder`` and removed at once.

    Raises
    ------
    ValueError
        ``"FLAG 'FINAL': folder 'FOLDER' cannot be written: REASON"``.
    """
    shown = str(final if final is not None else folder)
    try:
        fd, probe = tempfile.mkstemp(prefix=f".fslab-write-check-{os.getpid()}-", dir=folder)
    except OSError as exc:
        raise ValueError(f"{flag} {shown!r}: folder {str(folder)!r} cannot be written: "
                         f"{exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(probe)


def new_partial(final: Path) -> Path:
    """A new hidden partial sibling of ``final`` (the parent must exist)."""
    prefix = f".{final.name}.partial-{_host()}-{os.getpid()}-"
    try:
        tmp = Path(tempfile.mkdtemp(prefix=prefix, dir=final.parent))
    except OSError as exc:
        raise ValueError(f"cannot write in {str(final.parent)!r}: {exc.strerror or exc}") from None
    os.chmod(tmp, dir_mode())  # mkdtemp makes 0700
    return tmp


def replace_dir(tmp: Path, final: Path) -> Path:
    """Move the finished directory ``tmp`` to ``final``, replacing the folder there.

    ``final`` must be absent or a folder (callers check what it holds first).
    When a move is refused (a folder that cannot be written), ``final`` is left
    as it was and the error is one line naming it.
    """
    if final.is_dir() and not final.is_symlink():
        old = final.with_name(f".{final.name}.old-{_host()}-{os.getpid()}")
        try:
            os.replace(final, old)
        except OSError as exc:
            raise _cannot("replace the folder", final, exc) from None
        try:
            os.replace(tmp, final)
        except OSError as exc:
            os.replace(old, final)  # the old folder back in place
            raise _cannot("replace the folder", final, exc) from None
        shutil.rmtree(old, ignore_errors=True)
    elif final.exists() or final.is_symlink():
        raise ValueError(f"{str(final)!r} exists and is not a folder; not replaced")
    else:
        try:
            os.replace(tmp, final)
        except OSError as exc:
            if exc.errno in (errno.ENOTEMPTY, errno.EEXIST):  # appeared meanwhile
                raise ValueError(f"{str(final)!r} appeared while writing; not replaced") from None
            raise _cannot("create the folder", final, exc) from None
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
    on normal exit it gets the umask's mode (:func:`file_mode`) and replaces ``final`` in one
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
    try:
        fd, name = tempfile.mkstemp(prefix=f".{target.name}.partial-{_host()}-{os.getpid()}-",
                                    dir=target.parent)
    except OSError as exc:
        raise _cannot("write in", target.parent, exc) from None
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, file_mode())  # mkstemp makes 0600
        try:
            os.replace(tmp, target)
        except OSError as exc:
            raise _cannot("replace the file", target, exc) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise

