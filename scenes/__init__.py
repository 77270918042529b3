"""The shipped scene files (package data), one per case of the reference study.

A scene can be named by its file (``scenes/plexiglas_wave_orx.toml``) or, for
the shipped ones, by its name alone (``plexiglas_wave_orx``), which works from
any directory once fslab is installed.

>>> "plexiglas_wave_orx" in scene_names()
True
>>> scene_path("plexiglas_wave_orx").name
'plexiglas_wave_orx.toml'
"""

from __future__ import annotations

from pathlib import Path

from fslab.resources import resolve_shipped, shipped_file, shipped_names

__all__ = ["DEFAULT_SCENE", "resolve_scene", "scene_names", "scene_path"]

#: The scene of ``fslab demo``: the Plexiglas cosine wave, crests along y (OrX).
DEFAULT_SCENE = "plexiglas_wave_orx"


def scene_names() -> list[str]:
    """Names of the shipped scenes, sorted."""
    return shipped_names(__name__)


def scene_path(name: str) -> Path:
    """The file of the shipped scene ``name`` (with or without ``.toml``)."""
    return shipped_file(__name__, name, what="scene")


def resolve_scene(arg: str | Path) -> Path:
    """A scene on the command line: an existing file, else a shipped scene's name.

    Raises
    ------
    ValueError
        ``"scene file 'ARG' not found (...)"`` when it is neither.
    """
    return resolve_shipped(arg, __name__, what="scene file")
