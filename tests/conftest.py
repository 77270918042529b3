"""Shared test fixtures, and the order in which two test workers take the modules."""

from __future__ import annotations

import os
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

#: Key of pytest's cache (``.pytest_cache``) that keeps each module's seconds from the last
#: run that ran it: the workers of ``make test`` take the longest modules first.
MODULE_SECONDS = "fslab/module_seconds"
_seconds: defaultdict[str, float] = defaultdict(float)


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded random generator, so every test run sees the same data."""
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def image_cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One image cache (:mod:`fslab.render.image_cache`) for the whole test run.

    The pytest-xdist workers of a run share it: it lies in the run's temporary folder,
    above each worker's own. An image two modules render with the same recipe is rendered
    once and read bit for bit by the other; two workers asking for it at once wait on the
    key's lock, and an entry is written under a temporary name and renamed, so a reader
    never sees half of one. A run's folder is new, so every image is rendered at least
    once per run.
    """
    base = tmp_path_factory.getbasetemp()
    if "PYTEST_XDIST_WORKER" in os.environ:
        base = base.parent
    folder = base / "image-cache"
    folder.mkdir(exist_ok=True)
    return folder


def _module(nodeid: str) -> str:
    return nodeid.split("::", 1)[0]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """On a pytest-xdist worker, order the modules longest first by their last run's time.

    ``--dist loadfile`` hands each worker whole modules in the collection's order (with
    ``--no-loadscope-reorder``); a long module handed out last leaves the other worker
    idle while it runs. Modules never timed (a fresh clone, a new module) keep the
    collection's order, after the timed ones; the tests of a module keep theirs. Only
    the order of the modules changes: each builds its fixtures from its own files.
    """
    cache = getattr(config, "cache", None)
    if "PYTEST_XDIST_WORKER" not in os.environ or cache is None:
        return
    seconds = cache.get(MODULE_SECONDS, {})
    if not isinstance(seconds, dict) or not seconds:
        return
    first: dict[str, int] = {}
    for k, item in enumerate(items):
        first.setdefault(_module(item.nodeid), k)
    items.sort(key=lambda item: (-float(seconds.get(_module(item.nodeid), -1.0)),
                                 first[_module(item.nodeid)]))


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    """Add up each module's setup, call and teardown seconds (the workers' reports too)."""
    _seconds[_module(report.nodeid)] += report.duration


def pytest_sessionfinish(session: pytest.Session) -> None:
    """Keep the modules' seconds of a run on workers, the others' from earlier runs.

    Only the process that started the workers writes; a run in one process (``-n 0``, or
    one test picked out) times its modules less fully and leaves the cache as it was.
    """
    cache = getattr(session.config, "cache", None)
    workers = session.config.getoption("numprocesses", None)
    if hasattr(session.config, "workerinput") or cache is None or not workers or not _seconds:
        return
    seconds = cache.get(MODULE_SECONDS, {})
    if not isinstance(seconds, dict):
        seconds = {}
    seconds.update({m: round(s, 2) for m, s in _seconds.items()})
    cache.set(MODULE_SECONDS, seconds)
