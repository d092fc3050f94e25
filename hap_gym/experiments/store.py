"""A sweep's rows on disk: one JSON file per finished trial (atomically renamed, so whole or
absent), consolidated into rows.parquet and rows.csv."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from hap_gym.experiments.trial import LIST_COLUMNS


def write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def load_rows(out: Path) -> list[dict[str, Any]]:
    """Every finished row under `out/rows` (sorted by agent, task count, trial)."""
    rows = []
    for p in sorted((out / "rows").glob("*.json")):
        try:
            rows.append(json.loads(p.read_text()))
        except json.JSONDecodeError as e:  # cannot happen with atomic writes; say so if it does
            raise ValueError(f"{p}: not a complete row ({e})") from None
    return rows


def consolidate(out: Path) -> int:
    """rows/*.json -> rows.parquet + rows.csv (atomically replaced). Returns the row count."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    rows = load_rows(out)
    if not rows:
        return 0
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    full = [{c: r.get(c) for c in cols} for r in rows]
    table = pa.Table.from_pylist(full)
    tmp = out / ".rows.parquet.tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, out / "rows.parquet")
    flat = [
        {
            c: (json.dumps(v) if c in LIST_COLUMNS and not isinstance(v, str) else v)
            for c, v in r.items()
        }
        for r in full
    ]
    tmp = out / ".rows.csv.tmp"
    pacsv.write_csv(pa.Table.from_pylist(flat), tmp)
    os.replace(tmp, out / "rows.csv")
    return len(rows)
