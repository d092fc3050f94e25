"""What the commands print: JSON without NaN (`null` instead), `key: value` lines, tables."""

from __future__ import annotations

import json
import math
from typing import Any


def finite(value: Any) -> Any:
    """JSON-safe: NaN and infinities become null (JSON has neither), numpy scalars Python."""
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    if hasattr(value, "item") and getattr(value, "ndim", None) == 0:
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def table(rows: list[dict], cols: list[str]) -> None:
    """`rows` as aligned columns `cols` (floats to 3 significant digits, None as `-`)."""

    def fmt(v):
        return f"{v:.3g}" if isinstance(v, float) else ("-" if v is None else str(v))

    cells = [[fmt(finite(r.get(c))) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    print("  ".join(c.ljust(w) for c, w in zip(cols, widths, strict=True)))
    for row in cells:
        print("  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)))


def emit(result: dict, as_json: bool) -> None:
    """A command's result: indented JSON, or one `key: value` line per field."""
    result = finite(result)
    if as_json:
        print(json.dumps(result, indent=2, allow_nan=False))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
