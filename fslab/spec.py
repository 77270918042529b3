"""One setting's definition, read by every place that offers it.

A :class:`Setting` is a field's name, default, kind, bounds, unit and help: the
settings dataclass takes its default and check from it, the command line its
option's help and range, and a file that sets it (a setup file, a sweep spec) goes
through the dataclass. This module imports nothing heavy (a parser is built for
``fslab --help`` too); the check imports :mod:`fslab.validate` when it runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Generic, Literal, TypeVar, cast

from fslab.bounds import bounds_text

__all__ = ["Kind", "Setting"]


_T = TypeVar("_T")

#: What a :class:`Setting` holds: checked by :func:`fslab.validate.real`, ``integer``,
#: ``boolean``, ``choice`` or ``whole_pair``.
Kind = Literal["real", "integer", "boolean", "choice", "pair"]


@dataclass(frozen=True)
class Setting(Generic[_T]):
    """One setting's definition: its name, default, kind, bounds, unit and help.

    Every place that offers the setting reads it from here: the settings dataclass
    (its default and its check, :meth:`check`), the command line (the option's help,
    :meth:`help`, and its range, the same :meth:`check` under the option's name) and
    the files that set it (a setup file's ``[piv]``, a sweep spec), so that a default
    or a bound is written once.

    Parameters
    ----------
    name : str
        The field's name (with its unit: ``window_px``).
    default : object
        The value when not given (``None``: chosen from the run, as ``help`` says).
    text : str
        What it is, for the command line's help (without the range and the default).
    kind : {"real", "integer", "boolean", "choice", "pair"}
        Its type; ``pair`` is two whole numbers (a window's (height, width) px).
    unit : str
        Its unit (``"px"``, ``"mm"``), for the messages.
    gt, ge, lt, le : float, optional
        Its bounds.
    choices : tuple of str
        The allowed values of a ``choice``.
    optional : bool
        ``None`` is allowed (and means what ``help`` says).
    infinite : bool
        ``+inf`` is allowed beyond the bounds (a test turned off).

    Examples
    --------
    >>> radius = Setting("median_radius", 1, "neighbourhood half-size", "integer", ge=1, le=3)
    >>> radius.check("piv.median_radius", 4)
    Traceback (most recent call last):
    ...
    ValueError: piv.median_radius=4 is out of range: must be 1..3
    >>> radius.help()
    'neighbourhood half-size, 1..3 (default 1)'
    """

    name: str
    default: _T
    text: str
    kind: Kind
    unit: str = ""
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[str, ...] = ()
    optional: bool = False
    infinite: bool = False

    def check(self, where: str, value: object) -> _T:
        """``value`` normalised (``float``, ``int``, ``bool``, a pair), or one-line
        :class:`ValueError` naming ``where``."""
        from fslab import validate as v  # NumPy: only once a value is checked

        if value is None and self.optional:
            return cast(_T, None)
        if self.infinite and isinstance(value, float) and value == math.inf:
            return cast(_T, math.inf)
        checked: object
        if self.kind == "real":
            checked = v.real(where, value, unit=self.unit, gt=self.gt, ge=self.ge, lt=self.lt,
                           le=self.le)
        elif self.kind == "integer":
            checked = v.integer(where, value, ge=_whole(self.ge), le=_whole(self.le))
        elif self.kind == "boolean":
            checked = v.boolean(where, value)
        elif self.kind == "choice":
            checked = v.choice(where, value, self.choices)
        else:
            checked = v.whole_pair(where, value, ge=_whole(self.ge), unit=self.unit or "px")
        return cast(_T, checked)

    def range_text(self) -> str:
        """The allowed values in words: ``0 <= value < 1``, ``1..8``, ``>= 1``."""
        if self.kind == "integer" and self.ge is not None and self.le is not None:
            return f"{self.ge:g}..{self.le:g}"
        if self.kind == "choice":
            return ", ".join(self.choices)
        return bounds_text(gt=self.gt, ge=self.ge, lt=self.lt, le=self.le)

    def help(self, default: str | None = None) -> str:
        """The command line's help: the text, the range and the default (``default``: how
        to say it where it is not a plain value, e.g. chosen from the run)."""
        rng = "" if self.kind in ("boolean", "choice", "pair") else self.range_text()
        if default is None:
            shown = self.default
            default = ("none" if shown is None else str(shown).lower()
                       if isinstance(shown, bool) else f"{shown}")
        unit = f" {self.unit}" if self.unit and self.kind != "pair" else ""
        return f"{self.text}{', ' + rng + unit if rng else ''} (default {default})"


def _whole(bound: float | None) -> int | None:
    return None if bound is None else int(bound)
