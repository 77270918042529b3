"""The README's quick-suite numbers are those of the committed quick results file."""

from __future__ import annotations

import csv
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
_START = "<!-- quick-suite numbers: benchmarks/results/quick_256/results.csv -->"
_END = "<!-- end of quick-suite numbers -->"
_COLUMN = {"amplitude": "amplitude_error_rel_pct", "wavelength": "wavelength_error_rel_pct",
           "mean height": "mean_height_error_rel_pct", "largest error": "max_abs_error_mm"}
_UNIT = {"amplitude": "%", "wavelength": "%", "mean height": "%", "largest error": "mm"}


def test_the_readme_quotes_the_committed_quick_results() -> None:
    """Each quoted number is the file's, rounded to the digits the README shows: a
    regenerated file that moves one fails here until the README says the new number."""
    text = (REPO / "README.md").read_text()
    block = text[text.index(_START) + len(_START):text.index(_END)]
    rows = {(r["case"], r["method"], r["estimator"]): r for r in csv.DictReader(
        (REPO / "benchmarks" / "results" / "quick_256" / "results.csv").open())}
    quoted = [[c.strip() for c in line.strip().strip("|").split("|")]
              for line in block.splitlines() if line.startswith("| ")][1:]  # after the head
    assert len(quoted) >= 10
    for case, method, what, value in quoted:
        name, _, estimator = method.partition(" ")
        row = rows[(case, name, estimator or "-")]
        assert row["status"] == "ok", (case, method)
        number, unit = value.split(" ")
        assert unit == _UNIT[what], value
        decimals = len(number.partition(".")[2])
        sign = "+" if unit == "%" else ""
        assert re.fullmatch(r"[+-]?\d+(\.\d+)?", number)
        assert f"{float(row[_COLUMN[what]]):{sign}.{decimals}f}" == number, (case, method, what)
