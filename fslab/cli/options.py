"""Command-line options that are checked, never silently ignored or replaced by a default.

Two rules shared by the subcommands:

* a number given on the command line is used as given or refused: ``0`` is not
  read as "the default" (:func:`check_numbers`);
* an option that only one method or engine reads is refused, naming the method
  or engine it belongs to, when another is chosen (:func:`refuse_unused`). Such
  options have ``None`` as their argparse default, so that "not given" is told
  apart from "given the default value".

Both raise a one-line :class:`ValueError` naming the option and the value,
which the command line turns into one line on stderr and exit status 2, before
anything is written.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from fslab.spec import Setting

__all__ = ["Bounds", "check_numbers", "check_settings", "distinct_keys", "each_at_least",
           "given", "option_name",
           "refuse_unused"]

#: An option's dest and its range: (dest, lowest, highest), None for no bound.
Bounds = tuple[str, float | None, float | None]


def option_name(dest: str) -> str:
    """The command-line spelling of an argparse ``dest``: ``fcd_radius`` -> ``--fcd-radius``."""
    return "--" + dest.replace("_", "-")


def check_numbers(args: argparse.Namespace, bounds: Iterable[Bounds]) -> None:
    """Refuse a numeric option given outside its range (one line naming it and its value).

    Parameters
    ----------
    args : argparse.Namespace
    bounds : iterable of (str, float or None, float or None)
        Each option's ``dest`` and its lowest and highest allowed values (None: no
        bound). An option that was not given (None) is skipped.

    Raises
    ------
    ValueError
        ``--resolution=0 is out of range: must be 8..16384``.

    Examples
    --------
    >>> ns = argparse.Namespace(workers=0)
    >>> check_numbers(ns, [("workers", 1, None)])
    Traceback (most recent call last):
    ...
    ValueError: --workers=0 is out of range: must be >= 1
    """
    from fslab import validate as v  # NumPy: only once a command runs, not for --help

    for dest, lo, hi in bounds:
        value = getattr(args, dest)
        if value is None:
            continue
        where = option_name(dest)
        if isinstance(value, int):
            v.integer(where, value, ge=None if lo is None else int(lo),
                      le=None if hi is None else int(hi))
        else:
            v.real(where, value, ge=lo, le=hi)


def check_settings(args: argparse.Namespace, settings: Mapping[str, Setting[Any]]) -> None:
    """Refuse an option given outside the range of the setting it sets, as that setting's
    own check words it under the option's name (``--overlap=1.0 is out of range: must be
    0 <= value < 1``); an option not given (None) is skipped.

    Parameters
    ----------
    args : argparse.Namespace
    settings : mapping of str to Setting
        Per option ``dest``, the setting's definition (:class:`fslab.spec.Setting`).
    """
    for dest, setting in settings.items():
        value = getattr(args, dest)
        if value is not None:
            setting.check(option_name(dest), value)


def given(**options: Any) -> dict[str, Any]:
    """The options that were given (not None), to pass on as settings: those left out take
    the settings' own defaults, never a copy of them here.

    >>> given(overlap=0.75, n_passes=None)
    {'overlap': 0.75}
    """
    return {k: value for k, value in options.items() if value is not None}


def each_at_least(args: argparse.Namespace, dest: str, lowest: int) -> None:
    """Refuse a value of the list option ``dest`` below ``lowest`` (one line naming it).

    Examples
    --------
    >>> each_at_least(argparse.Namespace(refine=[0, -1]), "refine", 0)
    Traceback (most recent call last):
    ...
    ValueError: --refine=-1 is out of range: must be >= 0
    """
    for value in getattr(args, dest) or ():
        check_numbers(argparse.Namespace(**{dest: value}), ((dest, lowest, None),))


def refuse_unused(args: argparse.Namespace,
                  owners: Mapping[str, tuple[Callable[[argparse.Namespace], bool], str]]
                  ) -> None:
    """Refuse an option that the chosen method or engine does not read.

    Parameters
    ----------
    args : argparse.Namespace
    owners : mapping of str to (callable, str)
        Per option ``dest``: whether the command as given reads it, and what it
        belongs to (e.g. ``"the stereo method"``). An option left at None (not
        given) is never refused.

    Raises
    ------
    ValueError
        ``--fcd-radius 0.5: only the fcd engine reads it (this command runs --engine
        piv)``-like: one line naming the option, its value and what it belongs to.
    """
    for dest, (reads, belongs) in owners.items():
        value = getattr(args, dest)
        if value is None or reads(args):
            continue
        shown = "" if value is True else " " + (" ".join(map(str, value))
                                                if isinstance(value, list) else str(value))
        raise ValueError(f"{option_name(dest)}{shown}: {belongs}; it would be ignored here, "
                         "leave it out")


def distinct_keys(option: str, items: Iterable[str],
                  given: Mapping[str, str] | None = None) -> None:
    """Refuse a ``KEY=VALUE`` option that sets the same key twice.

    Argparse keeps every repeat of an ``append`` option; without this check the last
    one would silently win over the first.

    Parameters
    ----------
    option : str
        The option, e.g. ``"--set"``.
    items : iterable of str
        Its values, ``KEY=VALUE``; a value without ``=`` is left to the command's own
        parser (which refuses it).
    given : mapping of str to str, optional
        Keys already set by other options (key: the option as given, e.g.
        ``{"render.spp": "--spp 4"}``).

    Raises
    ------
    ValueError
        ``--set render.spp is given twice ('render.spp=4', then 'render.spp=8'): give it
        once``.
    """
    seen: dict[str, str] = dict(given or {})
    for item in items:
        key, sep, _ = item.partition("=")
        key = key.strip()
        if not sep or not key:
            continue
        if key in seen:
            raise ValueError(f"{option} {key} is given twice ({seen[key]!r}, then {item!r}): "
                             "give it once")
        seen[key] = item
