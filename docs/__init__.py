"""The documentation pages (package data), shipped so that an installed fslab has them.

``fslab docs`` lists them, ``fslab docs PAGE`` prints one and ``fslab docs PAGE --path``
says where it is on disk. In the source tree they are the Markdown files of ``docs/``.

>>> "architecture" in page_names()
True
>>> page_path("physics.md").name
'physics.md'
"""

from __future__ import annotations

from pathlib import Path

from fslab.resources import package_folder

__all__ = ["page_names", "page_path", "page_title"]


def page_names() -> list[str]:
    """Names of the shipped pages (file stems), sorted."""
    return sorted(p.stem for p in package_folder(__name__).glob("*.md"))


def page_path(name: str) -> Path:
    """The shipped page ``NAME.md`` (``name`` with or without the suffix).

    Raises
    ------
    ValueError
        No such page (one line naming the pages there are).
    """
    stem = name.removesuffix(".md")
    path = package_folder(__name__) / f"{stem}.md"
    if "/" in stem or "\\" in stem or not path.is_file():
        raise ValueError(f"no documentation page {name!r}; the pages: "
                         f"{', '.join(page_names())}")
    return path


def page_title(name: str) -> str:
    """The page's first heading, without its ``#`` marks."""
    for line in page_path(name).read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            return line.lstrip("#").strip()
    return name
