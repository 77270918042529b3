"""Output folders of ``fslab export``, ``fslab bench``, ``fslab sweep`` and ``fslab budget``:
nothing of the user's replaced.

The rule of a run directory (:class:`fslab.rundir.run.RunWriter`) applied to the folder a
command writes at ``-o``/``--out``: a command writes only into a folder that is new, empty,
or was made by fslab for the same command. fslab marks such a folder with
:data:`OUTPUT_MARKER` (a small JSON record: which command, which fslab, and for an export
the files it wrote). A folder written before that marker existed is recognised by its own
record: an export's :data:`EXPORT_MARKER_V1` (the list of its files), ``results.json`` of
schema ``fslab-bench/*``, ``sweep.json`` of a sweep, a budget's ``oat/`` and ``mc/`` sweeps.
Anything else, a path that is a file and a symbolic link are refused in one line naming the
folder, and nothing in it is touched.

Two ways of writing follow the rule:

- :func:`prepare_output_folder`: a command that fills its folder over a long time (bench,
  sweep, budget) updates its files in place (a bench re-renders or ``--reuse``-s its runs
  and replaces its report; a sweep or a budget resumes). ``overwrite=True`` starts over: the
  files and folders the command writes (:data:`OWNED`) are removed first, every other file
  in the folder is left as it is.
- :class:`StagedOutput`: a command whose files land together (export) writes them into a
  hidden sibling folder (:func:`fslab.rundir.atomic.new_partial`) and moves them in only when
  every one is complete: a new folder by one rename, into an existing folder file by file
  with the replaced files set aside and put back if a move fails, so that a write that fails
  leaves the folder as it was. A file of an earlier output is replaced only with
  ``overwrite``; a file the marker does not list is never replaced.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Literal, get_args

from fslab.rundir.atomic import (
    atomic_file,
    clean_stale,
    make_folder,
    make_parent,
    new_partial,
    replace_dir,
)

__all__ = ["EXPORT_MARKER_V1", "OUTPUT_MARKER", "OWNED", "OutputKind", "StagedOutput",
           "check_output_folder", "prepare_output_folder"]

#: The marker file fslab writes into the output folder of every command of :data:`OutputKind`.
OUTPUT_MARKER = ".fslab-output.json"

#: The marker an export wrote before :data:`OUTPUT_MARKER` (JSON: ``files``, the files it
#: wrote); such a folder is an export's, and the next export into it writes the new marker.
EXPORT_MARKER_V1 = ".fslab-export.json"

OutputKind = Literal["bench", "sweep", "budget", "export"]

#: The top-level names each command that fills its folder in place writes there
#: (``overwrite`` removes these); an export's own files are the ones its marker lists.
OWNED: dict[str, tuple[str, ...]] = {
    "bench": ("report.md", "report.html", "results.json", "results.csv", "figures", "runs"),
    "sweep": ("cases", "runs", "results.csv", "results.parquet", "sweep.json", "spec.toml"),
    "budget": ("oat", "mc", "budget.md", "budget.json", "sensitivities.csv", "monte_carlo.csv",
               "tornado.png", "monte_carlo.png"),
}


@dataclass(frozen=True)
class _Folder:
    """What a command finds at its output path."""

    exists: bool
    ours: bool  # it holds an earlier output of the same command
    files: frozenset[str]  # the files the marker lists (an export's), else empty
    marker_v1: bool = False  # the marker is an export's of before OUTPUT_MARKER


def _read_json(path: Path) -> object:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None


def _marker(folder: Path, kind: str, shown: str) -> tuple[str, frozenset[str], bool] | None:
    """``(made_by, files, v1)`` from the marker in ``folder``, or None where it has none.

    Raises
    ------
    ValueError
        A marker that is not a record fslab wrote (one line): the folder is not touched.
    """
    for name in (OUTPUT_MARKER, EXPORT_MARKER_V1):
        path = folder / name
        if not (path.exists() or path.is_symlink()):
            continue
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            if not isinstance(data, dict):
                raise TypeError("not a JSON object")
            made_by = "export" if name == EXPORT_MARKER_V1 else data["made_by"]
            if made_by not in get_args(OutputKind):
                raise ValueError(f"made_by {made_by!r} is not a command of fslab")
            files = data["files"] if made_by == "export" else []
            if not (isinstance(files, list) and all(isinstance(f, str) for f in files)):
                raise TypeError("files is not a list of names")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{shown}: {name} is not an fslab {kind} record ({exc}): not "
                             "touched; choose a new or empty folder") from None
        return str(made_by), frozenset(files), name == EXPORT_MARKER_V1
    return None


def _made_before_the_marker(folder: Path) -> str | None:
    """Which command made ``folder`` before fslab marked its folders, or None."""
    results = _read_json(folder / "results.json")
    if isinstance(results, dict) and str(results.get("schema", "")).startswith("fslab-bench/"):
        return "bench"
    summary = _read_json(folder / "sweep.json")
    if isinstance(summary, dict) and {"n_cases", "spec"} <= summary.keys():
        return "sweep"
    if (folder / "oat" / "sweep.json").is_file() and (folder / "mc").is_dir():
        return "budget"  # a budget's two sweeps
    return None


def _inspect(out: Path, kind: str, flag: str) -> _Folder:
    """The one rule: what ``out`` is, or a one-line refusal when ``kind`` may not write it."""
    if kind not in get_args(OutputKind):
        raise ValueError(f"output kind {kind!r}: expected one of "
                         + ", ".join(get_args(OutputKind)))
    shown = f"{flag} {str(out)!r}"
    if out.is_symlink():  # a link is neither followed nor replaced: name the folder it points to
        raise ValueError(f"{shown} is a symbolic link (to {os.readlink(out)!r}): "
                         "name the folder itself")
    if not out.exists():
        return _Folder(exists=False, ours=False, files=frozenset())
    if not out.is_dir():
        raise ValueError(f"{shown} is a file, not a folder: choose another path")
    try:
        entries = sorted(p.name for p in out.iterdir())
    except OSError as exc:
        raise ValueError(f"{shown}: cannot read the folder: {exc.strerror or exc}") from None
    if not entries:
        return _Folder(exists=True, ours=False, files=frozenset())
    marker = _marker(out, kind, shown)
    made_by = marker[0] if marker is not None else _made_before_the_marker(out)
    if made_by == kind:
        files, v1 = (marker[1], marker[2]) if marker is not None else (frozenset(), False)
        return _Folder(exists=True, ours=True, files=files, marker_v1=v1)
    what = (f"was made by fslab {made_by}" if made_by is not None
            else f"was not written by fslab {kind} (it holds {entries[0]!r}"
                 + (f" and {len(entries) - 1} more" if len(entries) > 1 else "")
                 + f", and no {OUTPUT_MARKER})")
    raise ValueError(f"{shown} {what}: not touched; choose a new or empty folder, "
                     f"or the folder of an earlier fslab {kind}")


def check_output_folder(out: Path, kind: OutputKind, *, flag: str = "--out") -> bool:
    """Refuse, in one line, an output folder that fslab's ``kind`` command did not make.

    Parameters
    ----------
    out : Path
        The folder the command is to write.
    kind : {"bench", "sweep", "budget", "export"}
        The command.
    flag : str
        The option named in the message.

    Returns
    -------
    bool
        True when ``out`` holds an earlier output of the same command, False when it is
        new or empty.

    Raises
    ------
    ValueError
        ``out`` is a file, a symbolic link, a folder that cannot be read, or a folder
        with files that another command or the user wrote.
    """
    return _inspect(out, kind, flag).ours


def _marker_text(kind: str, fslab_version: str, files: Iterable[str] | None = None) -> str:
    record: dict[str, object] = {
        "made_by": kind, "fslab": fslab_version,
        "note": f"written by fslab {kind}; fslab writes into this folder again only for "
                f"{kind}, and --overwrite replaces only its own files"}
    if files is not None:
        record["files"] = sorted(files)
    return json.dumps(record, indent=2) + "\n"


def prepare_output_folder(out: Path, kind: OutputKind, *, overwrite: bool = False,
                          fslab_version: str = "") -> list[Path]:
    """Create or take over ``out`` for ``kind``, a command that fills it in place.

    Parameters
    ----------
    out : Path
        The folder (created with its parents when missing).
    kind : {"bench", "sweep", "budget"}
        The command.
    overwrite : bool
        Remove the command's earlier files first (only the names of :data:`OWNED`).
    fslab_version : str
        Recorded in the marker.

    Returns
    -------
    list of Path
        What ``overwrite`` removed.

    Raises
    ------
    ValueError
        The folder is refused (:func:`check_output_folder`) or cannot be created (one
        line).
    """
    if kind not in OWNED:
        raise ValueError(f"output kind {kind!r}: expected one of {', '.join(OWNED)} "
                         "(an export writes through StagedOutput)")
    check_output_folder(out, kind)
    make_folder(out, flag="--out")  # created, and a file can be made in it: one line if not
    removed = []
    if overwrite:
        for name in OWNED[kind]:
            p = out / name
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            elif p.exists() or p.is_symlink():
                p.unlink()
            else:
                continue
            removed.append(p)
    with atomic_file(out / OUTPUT_MARKER) as tmp:
        tmp.write_text(_marker_text(kind, fslab_version), encoding="utf-8")
    return removed


class StagedOutput:
    """Stage an output next to ``out_dir`` and move all its files in with :meth:`commit`.

    Use as a context manager: :attr:`tmp` is the staging folder to write the files into;
    it is removed on leaving the block, so nothing appears at ``out_dir`` unless
    :meth:`commit` ran to its end.

    Parameters
    ----------
    out_dir : Path
        The folder of the user's choice.
    kind : {"export"}
        The command, recorded in the marker and named in the messages.
    overwrite : bool
        Replace files an earlier output of ``kind`` wrote there.
    flag : str
        The option named in the messages.

    Raises
    ------
    ValueError
        One line: ``out_dir`` is refused (:func:`check_output_folder`), or cannot be
        created or written (the staged files land only where every one can).
    """

    def __init__(self, out_dir: str | Path, *, kind: OutputKind = "export",
                 overwrite: bool = False, flag: str = "-o") -> None:
        self.out = Path(out_dir)
        self.kind = kind
        self.shown = f"{flag} {str(out_dir)!r}"
        self.overwrite = overwrite
        found = _inspect(self.out, kind, flag)
        if found.exists and not os.access(self.out, os.W_OK | os.X_OK):
            raise ValueError(f"{self.shown}: the folder is not writable")
        self.owned: frozenset[str] | None = found.files if found.exists else None  # None: new
        self._marker_v1 = found.marker_v1
        make_parent(self.out.absolute())
        clean_stale(self.out.absolute())
        self.tmp = new_partial(self.out.absolute())

    def __enter__(self) -> StagedOutput:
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
                raise ValueError(f"{self.shown}: {name} is not a file of an fslab "
                                 f"{self.kind} (not in its marker): not replaced")
            if not self.overwrite:
                raise ValueError(f"{self.shown}: {name} exists (an earlier {self.kind}): "
                                 "pass --overwrite to replace it")
            if target.is_dir():
                raise ValueError(f"{self.shown}: {name} is a folder: not replaced")

    def commit(self, files: Iterable[Path]) -> list[Path]:
        """Move the staged ``files`` (in :attr:`tmp`) into the folder; returns their paths.

        Raises
        ------
        ValueError
            If one would replace a file that is not an earlier output's, or one of an
            earlier output without ``overwrite``; nothing is moved then.
        """
        names = [Path(f).name for f in files]
        if self.owned is None and (self.out.exists() or self.out.is_symlink()):
            raise ValueError(f"{self.shown} appeared while the {self.kind} was written: "
                             f"not touched; run fslab {self.kind} again")
        self._check(names)
        from fslab import __version__

        (self.tmp / OUTPUT_MARKER).write_text(
            _marker_text(self.kind, __version__, (self.owned or set()) | set(names)),
            encoding="utf-8")
        try:
            if self.owned is None:
                replace_dir(self.tmp, self.out.absolute())
            else:
                self._move_in([*names, OUTPUT_MARKER])
        except OSError as exc:
            raise ValueError(f"{self.shown}: cannot move the {self.kind} in: "
                             f"{exc.strerror or exc}; the folder is as it was") from None
        if self._marker_v1:  # the new marker holds what the old one listed
            (self.out / EXPORT_MARKER_V1).unlink(missing_ok=True)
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
