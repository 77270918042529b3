"""A case's checked numbers over a family of renders that differ only in their random draws.

Run as ``.venv/bin/python benchmarks/scripts/seed_spread.py CASE [CASE ...] [--suite quick]
[--seeds 0 1 2 3 4 5] [--out DIR] [--json FILE]``.

Each case of the suite is rendered and reconstructed once per seed, with
``render.seed`` (the sub-pixel sample pattern in geometric mode, the path tracer's samples
in physical mode) and ``sensor.seed`` (the sensor's noise) set to the seed and the seed + 1
(the suite's own run is seed 0: ``render.seed = 0``, ``sensor.seed = 1``), and nothing else
changed. For every metric the shipped thresholds check, the table gives each seed's value,
the largest magnitude and the threshold, and how many seeds miss it. A threshold that is
twice one draw's value is only as good as that draw: where the spread over seeds is as
large as the value, the threshold should come from the spread (the largest magnitude), and
a case whose estimator is decided by the draw is the estimator's limit there, not a
regression.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path
from typing import Any

from fslab.benchmarks.cases import run_case
from fslab.benchmarks.report.thresholds import load_thresholds
from fslab.benchmarks.shipped import thresholds_path
from fslab.benchmarks.suite.catalogue import get_suite

__all__ = ["main", "spread"]


def spread(suite: str, names: list[str], seeds: list[int], out: Path) -> list[dict[str, Any]]:
    """Each checked metric of each case, per seed: rows of case, method key, metric, values
    (one per seed, None where the method failed), the threshold's ``max_abs`` and ``min``."""
    cases = {c.name: c for c in get_suite(suite)}
    unknown = [n for n in names if n not in cases]
    if unknown:
        raise SystemExit(f"seed_spread: no case {', '.join(unknown)} in the {suite} suite")
    limits = load_thresholds(thresholds_path(), suite).limits
    table: list[dict[str, Any]] = []
    for name in names:
        spec = cases[name].spec
        by_seed = []
        for seed in seeds:
            seeded = dataclasses.replace(
                spec, name=f"{name}_seed{seed}",
                overrides=(*spec.overrides, f"render.seed={seed}", f"sensor.seed={seed + 1}"))
            rows = run_case(seeded, out / "runs", reuse=True, figures=False)
            by_seed.append({r.method_key: r for r in rows if r.ok})
            print(f"{name}: seed {seed} done", flush=True)
        for (case, key, metric), lim in sorted(limits.items()):
            if case != name:
                continue
            values = [None if key not in rows else rows[key].value(metric) for rows in by_seed]
            table.append({"case": case, "method": key, "metric": metric, "seeds": seeds,
                          "values": values, "max_abs": lim.max_abs, "min": lim.min})
    return table


def _misses(row: dict[str, Any]) -> int:
    n = 0
    for v in row["values"]:
        if v is None or (row["max_abs"] is not None and abs(v) > row["max_abs"]) or (
                row["min"] is not None and v < row["min"]):
            n += 1
    return n


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="+", help="case names of the suite (fslab bench --list)")
    parser.add_argument("--suite", default="quick", choices=("quick", "thesis"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    parser.add_argument("--out", type=Path, help="keep the runs here (default: a temporary "
                        "folder, removed at the end)")
    parser.add_argument("--json", type=Path, help="also write the table here")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        table = spread(args.suite, args.cases, args.seeds, args.out or Path(tmp))
    print("| case | method | metric | " + " | ".join(f"seed {s}" for s in args.seeds)
          + " | largest | threshold | misses |")
    print("|---|---|---|" + "---|" * len(args.seeds) + "---|---|---|")
    for row in table:
        values = [v for v in row["values"] if v is not None]
        cells = " | ".join("failed" if v is None else f"{v:+.4g}" for v in row["values"])
        largest = f"{max(abs(v) for v in values):.4g}" if values else "-"
        limit = " ".join(part for part in (
            None if row["max_abs"] is None else f"<= {row['max_abs']:g}",
            None if row["min"] is None else f">= {row['min']:g}") if part)
        print(f"| {row['case']} | {row['method']} | {row['metric']} | {cells} | {largest} | "
              f"{limit} | {_misses(row)} |")
    if args.json is not None:
        args.json.write_text(json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
