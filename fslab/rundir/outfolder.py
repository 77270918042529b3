"""Output folders of ``fslab bench``, ``fslab sweep`` and ``fslab budget``: nothing of the
user's replaced.

The rule of a run directory (:class:`fslab.rundir.run.RunWriter`) applied to a folder that a
command fills with many files over a long time: a command writes only into a folder that is
new, empty, or was made by fslab for the same command. fslab marks such a folder with
:data:`OUTPUT_MARKER` (a small JSON record: which command, which fslab); a folder written
before the marker existed is recognised by its own record (``results.json`` of schema
``fslab-bench/*``, ``sweep.json`` of a sweep, a budget's ``oat/`` and ``mc/`` sweeps).
Anything else is refused in one line naming the folder and one of its files, and nothing
in it is touched.

In its own folder a command updates its files in place (a bench re-renders or ``--reuse``-s
its runs and replaces its report; a sweep or a budget resumes). ``overwrite=True`` starts over: the
files and folders the command writes (:data:`OWNED`) are removed first, every other file in
the folder is left as it is.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Literal

from fslab.rundir.atomic import atomic_file, make_folder

__all__ = ["OUTPUT_MARKER", "OWNED", "OutputKind", "check_output_folder",
           "prepare_output_folder"]

#: The marker file fslab writes into a ``bench``, ``sweep`` or ``budget`` output folder.
OUTPUT_MARKER = ".fslab-output.json"

OutputKind = Literal["bench", "sweep", "budget"]

#: The top-level names each command writes into its folder (``overwrite`` removes these).
OWNED: dict[str, tuple[str, ...]] = {
    "bench": ("report.md", "report.html", "results.json", "results.csv", "figures", "runs"),
    "sweep": ("cases", "runs", "results.csv", "results.parquet", "sweep.json", "spec.toml"),
    "budget": ("oat", "mc", "budget.md", "budget.json", "sensitivities.csv", "monte_carlo.csv",
               "tornado.png", "monte_carlo.png"),
}


def _read_json(path: Path) -> object:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None


def _made_by(folder: Path) -> str | None:
    """Which fslab command made ``folder`` (``"bench"``, ``"sweep"``), or None."""
    marker = _read_json(folder / OUTPUT_MARKER)
    if isinstance(marker, dict) and marker.get("made_by") in OWNED:
        return str(marker["made_by"])
    results = _read_json(folder / "results.json")
    if isinstance(results, dict) and str(results.get("schema", "")).startswith("fslab-bench/"):
        return "bench"
    summary = _read_json(folder / "sweep.json")
    if isinstance(summary, dict) and {"n_cases", "spec"} <= summary.keys():
        return "sweep"
    if (folder / "oat" / "sweep.json").is_file() and (folder / "mc").is_dir():
        return "budget"  # a budget's two sweeps, from before the marker
    return None


def check_output_folder(out: Path, kind: OutputKind, *, flag: str = "--out") -> bool:
    """Refuse, in one line, an output folder that fslab's ``kind`` command did not make.

    Parameters
    ----------
    out : Path
        The folder the command is to write.
    kind : {"bench", "sweep", "budget"}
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
        ``out`` is a file, or a folder with files that another command or the user wrote.
    """
    if kind not in OWNED:
        raise ValueError(f"output kind {kind!r}: expected one of {', '.join(OWNED)}")
    if not (out.exists() or out.is_symlink()):
        return False
    if not out.is_dir():
        raise ValueError(f"{flag} {str(out)!r} is a file, not a folder: choose another path")
    entries = sorted(p.name for p in out.iterdir())
    if not entries:
        return False
    made_by = _made_by(out)
    if made_by == kind:
        return True
    what = (f"was made by fslab {made_by}" if made_by is not None
            else f"holds files fslab did not write ({entries[0]!r}"
                 + (f" and {len(entries) - 1} more)" if len(entries) > 1 else ")"))
    raise ValueError(f"{flag} {str(out)!r} {what}: not touched; choose a new or empty folder, "
                     f"or the folder of an earlier fslab {kind}")


def prepare_output_folder(out: Path, kind: OutputKind, *, overwrite: bool = False,
                          fslab_version: str = "") -> list[Path]:
    """Create or take over ``out`` for ``kind`` after :func:`check_output_folder` passed.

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
        The folder cannot be created (one line).
    """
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
        tmp.write_text(json.dumps(
            {"made_by": kind, "fslab": fslab_version,
             "note": f"written by fslab {kind}; fslab writes into this folder again only for "
                     f"{kind}, and --overwrite removes only its own files"}, indent=2) + "\n",
            encoding="utf-8")
    return removed
