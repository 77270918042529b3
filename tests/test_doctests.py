"""The examples in the docstrings run, and give what they show.

Every module of the ``fslab`` namespace is imported under its one name and its
doctests are run (the equivalent of ``pytest --doctest-modules`` for a package
whose source folders are mapped into one namespace).
"""

from __future__ import annotations

import doctest
import importlib

import pytest

from tests._namespace import modules

MODULES = sorted(name for name in modules() if not name.endswith("__main__"))


def test_the_walk_finds_every_layer() -> None:
    for package in ("fslab.render", "fslab.reconstruct", "fslab.benchmarks", "fslab.cli",
                    "fslab.scenes"):
        assert package in MODULES


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for test in finder.find(module, name):
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
