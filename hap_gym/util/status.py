"""Status lines for the long first runs (the numba compile, a decomposition not cached yet).

They go through the `hap_gym.status` logger, which `import hap_gym` points at stderr (one
`hap-gym: ...` line each; stdout stays free for JSON). A program that wants silence sets
`logging.getLogger("hap_gym.status").setLevel(logging.WARNING)`.
"""

from __future__ import annotations

import contextlib
import logging
import sys
from collections.abc import Callable, Iterator
from typing import Any

LOGGER = logging.getLogger("hap_gym.status")


_writers: list[Callable[[str], None]] = []  # innermost last; none: plain stderr


class _StderrHandler(logging.Handler):
    """Writes to the current `sys.stderr` (not the one at import: test capture swaps it), or
    through the writer a progress bar installed (so lines do not tear the bar)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            line = f"hap-gym: {self.format(record)}"
            if _writers:
                _writers[-1](line)
            else:
                sys.stderr.write(line + "\n")
                sys.stderr.flush()
        except Exception:  # noqa: BLE001  (logging's contract: a handler never raises)
            self.handleError(record)


@contextlib.contextmanager
def lines_through(write: Callable[[str], None]) -> Iterator[None]:
    """Within the block, status lines go through `write` (e.g. `tqdm.write`)."""
    _writers.append(write)
    try:
        yield
    finally:
        _writers.remove(write)


def configure() -> None:
    """Attach the stderr handler once (`import hap_gym` calls this)."""
    if not any(isinstance(h, _StderrHandler) for h in LOGGER.handlers):
        LOGGER.addHandler(_StderrHandler())
        LOGGER.setLevel(logging.INFO)
        LOGGER.propagate = False


def status(message: str) -> None:
    """One status line."""
    LOGGER.info(message)


def subspace_status(name: str, total: int) -> Callable[[Any], None]:
    """A decomposition progress callback (see `hap.decompose.ProgressInfo`: `subspace`,
    `size`, `kept`, `coverage`, `base_index`, `elapsed`) that reports each subspace as a line."""

    def cb(p: Any) -> None:
        note = "" if p.kept else " (below min_subspace_size: not kept, the search stops)"
        status(
            f"{name}: subspace {p.subspace + 1}/{total}: {p.size} poses at base {p.base_index}, "
            f"coverage {p.coverage:.0%}, {p.elapsed:.0f} s{note}"
        )

    return cb
