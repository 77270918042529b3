"""``fslab docs``: the documentation pages shipped with fslab (list, print, or locate one)."""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["add_parser", "run"]

_DESCRIPTION = """\
The documentation pages installed with fslab (the docs/ folder of the source tree):
without PAGE, list them with their titles and the folder they are in; with PAGE, print
it (Markdown); with --path, print only where it is."""

_EPILOG = """\
examples:
  fslab docs                      # the pages and their folder
  fslab docs setup-file           # how to describe your own setup's images
  fslab docs physics --path       # open it in your editor or Markdown viewer"""


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``docs`` subcommand to an ``argparse`` subparsers object.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        From ``parser.add_subparsers()``.

    Returns
    -------
    argparse.ArgumentParser
        The subcommand's parser (dispatch with :func:`run`).
    """
    p: argparse.ArgumentParser = subparsers.add_parser(
        "docs", help="list, print or locate the documentation pages shipped with fslab",
        description=_DESCRIPTION, epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("page", nargs="?", metavar="PAGE",
                   help="a page's name (e.g. physics, setup-file; .md may be given)")
    p.add_argument("--path", action="store_true", help="print the page's path, not its text")
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``fslab docs`` with parsed arguments; 0 done, 2 no such page (ValueError)."""
    from fslab.docs import page_names, page_path, page_title

    if args.page is None:
        names = page_names()
        if args.path:
            print(page_path(names[0]).parent)
            return 0
        width = max(map(len, names))
        for name in names:
            print(f"{name:{width}s}  {page_title(name)}")
        print(f"\nin {page_path(names[0]).parent}; fslab docs PAGE prints one")
        return 0
    path = page_path(args.page)
    print(path if args.path else path.read_text(encoding="utf-8"), end="" if not args.path
          else "\n")
    return 0
