"""Fixtures that several reconstruction test modules share."""

from __future__ import annotations

from pathlib import Path

import pytest

from fslab.rundir import ReconResult
from tests.reconstruct._fsss_cases import WAVE, fsss_case


@pytest.fixture(scope="session")
def nominal_wave(tmp_path_factory: pytest.TempPathFactory,
                 image_cache_dir: Path) -> tuple[Path, ReconResult]:
    """The OrX wave without imperfections, rendered and reconstructed by FS-SS as
    :func:`~tests.reconstruct._fsss_cases.fsss_case` does: the reference every imperfection
    test compares its case with, built once per test process.

    Its run is read only: a test that reconstructs it with other settings copies it first.
    """
    run = tmp_path_factory.mktemp("nominal") / "wave"
    return run, fsss_case(run, WAVE, {}, image_cache_dir)
