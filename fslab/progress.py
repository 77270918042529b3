"""Progress: a tqdm bar on a terminal, one line per stage anywhere else.

A bar redraws itself with carriage returns many times a second; in a log file, a pipe or a
CI job that is a flood of partial lines. :func:`progress_bar` gives tqdm's own rule for that
(``disable=None``: no bar when its stream, standard error, is not a terminal), and
:func:`stage` says each stage there in one line instead (``DESC: TEXT``), so that a log
still shows where a long command is. On a terminal a stage is the bar's postfix.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import Any

__all__ = ["progress_bar", "stage"]


def progress_bar(iterable: Iterable[Any] | None = None, *, enabled: bool = True,
                 **kwargs: Any) -> Any:
    """A ``tqdm`` bar on standard error when ``enabled`` and standard error is a terminal.

    Parameters
    ----------
    iterable : iterable, optional
        What the bar iterates over (as ``tqdm(iterable)``).
    enabled : bool
        False: no bar and no stage lines (a command's ``--quiet``).
    **kwargs
        Passed to ``tqdm`` (``total``, ``desc``, ``unit``, ...).

    Returns
    -------
    tqdm.tqdm
        The bar (disabled off a terminal); :func:`stage` knows whether to print lines.
    """
    from tqdm import tqdm

    kwargs.setdefault("file", sys.stderr)
    bar = tqdm(iterable, disable=None if enabled else True, **kwargs)
    bar.fslab_stage_lines = bool(enabled and bar.disable)
    bar.fslab_desc = str(kwargs.get("desc") or "")  # a disabled tqdm keeps no desc
    return bar


def stage(bar: Any, text: str) -> None:
    """Say a stage of ``bar``'s work: its postfix on a terminal, else one line on stderr.

    Parameters
    ----------
    bar : tqdm.tqdm
        A bar from :func:`progress_bar` (any other bar gets the postfix only).
    text : str
        The stage, e.g. ``"vertical/measurement"``.
    """
    if getattr(bar, "fslab_stage_lines", False):
        desc = getattr(bar, "fslab_desc", "")
        print(f"{desc}: {text}" if desc else text, file=sys.stderr, flush=True)
    elif not bar.disable:
        bar.set_postfix_str(text)
