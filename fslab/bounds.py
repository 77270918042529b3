"""How a range of allowed values is said, in checks' messages and in options' help.

Imports nothing, so that building the command line's parser (``fslab --help``) stays cheap.
"""

from __future__ import annotations

__all__ = ["bounds_text"]


def bounds_text(*, gt: float | None = None, ge: float | None = None, lt: float | None = None,
                le: float | None = None) -> str:
    """Bounds in words, as every message of :mod:`fslab.validate` and every option's help
    say them.

    >>> bounds_text(ge=0, lt=1), bounds_text(gt=0), bounds_text(le=5)
    ('0 <= value < 1', '> 0', '<= 5')
    """
    lower = f"{gt:g} <" if gt is not None else f"{ge:g} <=" if ge is not None else ""
    upper = f"< {lt:g}" if lt is not None else f"<= {le:g}" if le is not None else ""
    if lower and upper:
        return f"{lower} value {upper}"
    if gt is not None:
        return f"> {gt:g}"
    if ge is not None:
        return f">= {ge:g}"
    return upper
