"""The folder an export writes into: only fslab's own files are ever replaced, all at once.

An export writes into a folder that is new, empty, or was made by an earlier export
(it holds the marker :data:`MARKER`, which lists the files fslab wrote there); any other
folder, and a path that is a file, is refused in one line and not touched. A file of an
earlier export is replaced only with ``overwrite``; a file the marker does not list is
never replaced.

The files are first written into a hidden sibling folder (:func:`fslab.rundir.atomic.
new_partial`) and moved in only when every one is complete: a new folder by one rename,
into an existing folder file by file with the replaced files set aside and put back if a
move fails. An export that fails leaves the folder as it was.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType

from fslab.rundir.atomic import clean_stale, make_parent, new_partial, replace_dir

__all__ = ["MARKER", "ExportFolder"]

#: The file that marks a folder as written by ``fslab export`` (JSON: the files written).
MARKER = ".fslab-export.json"


def _owned(folder: Path, shown: str) -> set[str]:
    """The files an earlier export wrote in ``folder`` (from its marker)."""
    marker = folder / MARKER
    try:
        data = json.loads(marker.read_text())
        files = data["files"]
        if not (isinstance(files, list) and all(isinstance(f, str) for f in files)):
            raise TypeError("files is not a list of names")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"-o {shown!r}: {MARKER} is not an fslab export record ({exc}): "
                         "not touched; choose a new or empty folder") from None
    return set(files)


class ExportFolder:
    """Stage an export next to ``out_dir`` and move it in with :meth:`commit`.

    Use as a context manager: :attr:`tmp` is the staging folder to write the files into;
    it is removed on leaving the block, so nothing appears at ``out_dir`` unless
    :meth:`commit` ran to its end.

    Parameters
    ----------
    out_dir : Path
        The folder of the user's choice.
    overwrite : bool
        Replace files an earlier export wrote there.

    Raises
    ------
    ValueError
        One line: ``out_dir`` is a file, a folder that is neither empty nor an export's,
        or cannot be created or written.
    """

    def __init__(self, out_dir: str | Path, *, overwrite: bool = False) -> None:
        self.out = Path(out_dir)
        self.shown = str(out_dir)
        self.overwrite = overwrite
        self.owned: set[str] | None = None  # None: the folder is new
        out = self.out
        if out.is_symlink():
            # a link is neither followed nor replaced: name the folder it points to
            raise ValueError(f"-o {self.shown!r} is a symbolic link (to {os.readlink(out)!r}): "
                             "name the folder itself")
        if out.exists() and not out.is_dir():
            raise ValueError(f"-o {self.shown!r} is a file, not a folder: choose a folder")
        if out.is_dir():
            try:
                names = [p.name for p in out.iterdir()]
            except OSError as exc:
                raise ValueError(f"-o {self.shown!r}: cannot read the folder: "
                                 f"{exc.strerror or exc}") from None
            if MARKER in names:
                self.owned = _owned(out, self.shown)
            elif names:
                raise ValueError(f"-o {self.shown!r} is not empty and was not written by "
                                 f"fslab export (no {MARKER}): not touched; choose a new or "
                                 "empty folder")
            else:
                self.owned = set()
            if not os.access(out, os.W_OK | os.X_OK):
                raise ValueError(f"-o {self.shown!r}: the folder is not writable")
        make_parent(out.absolute())
        clean_stale(out.absolute())
        self.tmp = new_partial(out.absolute())

    def __enter__(self) -> ExportFolder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)

    def _check(self, names: Iterable[str]) -> None:
        for name in names:
            target = self.out / name
            if not (target.exists() or target.is_symlink()):
                continue
            if self.owned is None or name not in self.owned:
                raise ValueError(f"-o {self.shown!r}: {name} is not a file of an fslab "
                                 f"export (not in {MARKER}): not replaced")
            if not self.overwrite:
                raise ValueError(f"-o {self.shown!r}: {name} exists (an earlier export): "
                                 "pass --overwrite to replace it")
            if target.is_dir():
                raise ValueError(f"-o {self.shown!r}: {name} is a folder: not replaced")

    def commit(self, files: Iterable[Path]) -> list[Path]:
        """Move the staged ``files`` (in :attr:`tmp`) into the folder; returns their paths.

        Raises
        ------
        ValueError
            If one would replace a file that is not an export's, or one of an earlier
            export without ``overwrite``; nothing is moved then.
        """
        names = [Path(f).name for f in files]
        if self.owned is None and (self.out.exists() or self.out.is_symlink()):
            raise ValueError(f"-o {self.shown!r} appeared while the export was written: "
                             "not touched; export again")
        self._check(names)
        from fslab import __version__

        owned = sorted((self.owned or set()) | set(names))
        (self.tmp / MARKER).write_text(json.dumps(
            {"written_by": f"fslab {__version__} export", "files": owned}, indent=2) + "\n")
        try:
            if self.owned is None:
                replace_dir(self.tmp, self.out.absolute())
            else:
                self._move_in([*names, MARKER])
        except OSError as exc:
            raise ValueError(f"-o {self.shown!r}: cannot move the export in: "
                             f"{exc.strerror or exc}; the folder is as it was") from None
        return [self.out / n for n in names]

    def _move_in(self, names: list[str]) -> None:
        """Move the staged files in; if one move fails, put every file back as it was."""
        aside = self.tmp / ".replaced"
        aside.mkdir()
        done: list[tuple[Path, Path | None]] = []
        try:
            for name in names:
                target = self.out / name
                backup = None
                if target.exists():
                    backup = aside / name
                    os.replace(target, backup)
                try:
                    os.replace(self.tmp / name, target)
                except BaseException:
                    if backup is not None:
                        os.replace(backup, target)
                    raise
                done.append((target, backup))
        except BaseException:
            for target, backup in reversed(done):
                target.unlink(missing_ok=True)
                if backup is not None:
                    os.replace(backup, target)
            raise
