"""The paper's experiments: resumable benchmark sweeps on local workers or a Ray cluster
(`sweep`, `executors`, `trial`) and the report of its figures and tables (`report`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def add_parsers(subparsers: Any, machine_reference: Callable[[], float] | None = None) -> None:
    """Register `benchmark` and `report` on the CLI's subparsers."""
    from hap_gym.experiments import report, sweep

    sweep.add_parser(subparsers, machine_reference)
    report.add_parser(subparsers)
