"""The sweep's tidy results table: ``results.csv`` (and ``results.parquet`` with pyarrow)."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from fslab.benchmarks.cases import METRIC_KEYS
from fslab.rundir.atomic import atomic_file

__all__ = ["atomic_write_text", "csv_text", "read_table", "write_table"]

_FIRST_COLUMNS = ("case", "index", "sweep", "scene", "method", "estimator", "status", "error")
_LAST_COLUMNS = ("amplitude_ratio", "amplitude_ratio_im", "piv_rms_px", "render_s", "recon_s",
                 "case_wall_s", "worker", "failure", "run_dir")
def atomic_write_text(path: Path, text: str) -> None:
    with atomic_file(path) as tmp:
        tmp.write_text(text)


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, list | tuple | dict):
        return json.dumps(value)
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


def csv_text(rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None = None) -> str:
    """``rows`` as CSV text: ``columns`` (default: every key, in first-seen order), list
    and dict values as JSON text, missing values empty, non-finite floats as ``nan``/``inf``."""
    if columns is None:
        columns = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore",
                            lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: _cell(r.get(k)) for k in columns})
    return buf.getvalue()


def write_table(rows: Sequence[Mapping[str, Any]], out: str | Path) -> list[Path]:
    """Write the tidy table ``out/results.csv`` (and ``results.parquet`` with pyarrow).

    Columns: identification first (case, index, sweep, scene, method,
    estimator, status, error), then parameters, metrics, timings; list values
    as JSON text; missing values empty. Written atomically, both files with mode 0644.

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out)
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys and k != "traceback"]
    metric = [k for k in METRIC_KEYS if k in keys]
    first = [k for k in _FIRST_COLUMNS if k in keys]
    last = [k for k in _LAST_COLUMNS if k in keys]
    params = [k for k in keys if k not in first + metric + last]
    columns = first + params + metric + last
    written = [out / "results.csv"]
    atomic_write_text(written[0], csv_text(rows, columns))
    try:
        import pyarrow as pa  # type: ignore[import-not-found, unused-ignore]
        import pyarrow.parquet as pq  # type: ignore[import-not-found, unused-ignore]
    except ImportError:
        return written
    # the CSV's columns in its order (from_pylist would keep only the first row's keys and
    # drop a column that only later rows have, such as the metrics after a failed case)
    table = pa.Table.from_pydict({k: [(json.dumps(v) if isinstance(v, list | tuple | dict)
                                       else v) for v in (r.get(k) for r in rows)]
                                  for k in columns})
    with atomic_file(out / "results.parquet") as tmp:
        pq.write_table(table, str(tmp))
    written.append(out / "results.parquet")
    return written


def read_table(path: str | Path) -> list[dict[str, Any]]:
    """Read ``results.csv`` (a file or a sweep output directory) back as typed rows.

    Numbers become int/float, empty cells None, JSON arrays lists; the rest stays text.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "results.csv"
    if not p.is_file():
        raise ValueError(f"results table {str(p)!r} not found")
    rows = []
    with p.open(newline="") as f:
        for raw in csv.DictReader(f):
            rows.append({k: _typed(v) for k, v in raw.items()})
    return rows


def _typed(text: str | None) -> Any:
    if text is None or text == "":
        return None
    if text[0] in "[{":
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            return text
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text
