"""`hap-gym benchmark ENV`: the paper's sweep (agents × task counts × trials), resumable.

Layout of `--out DIR`:
- `sweep.json`: the sweep's settings (a resumed run must match them) and its runs' wall times;
- `rows/<agent>__<tasks>__<trial>.json`: one finished trial each, written to a temporary file and
  renamed, so a row is on disk whole or not at all; a resumed sweep skips the rows present;
- `rows.parquet` and `rows.csv`: all rows, consolidated at the end of each run (list columns:
  native lists in Parquet, JSON text in the CSV);
- the report (`hap-gym report DIR`), regenerated at the end.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from hap_gym.experiments.executors import check_ray_address, make_executor
from hap_gym.experiments.store import consolidate, write_atomic
from hap_gym.experiments.trial import SweepConfig, TrialKey

PAPER_TASKS = (5, 10, 15, 20, 25, 30)
SETTINGS = ("env", "agents", "tasks", "trials", "seed", "motion")


def parse_list(text: str, name: str, cast: Callable[[str], Any] = str) -> list:
    """A comma-separated CLI list; an empty or malformed item names the flag."""
    items = [x.strip() for x in str(text).split(",")]
    if not items or any(not x for x in items):
        raise ValueError(f"{name}: expected a comma-separated list, got {text!r}")
    try:
        out = [cast(x) for x in items]
    except ValueError:
        raise ValueError(
            f"{name}: expected a comma-separated list of integers, got {text!r}"
        ) from None
    if len(set(out)) != len(out):
        raise ValueError(f"{name}: duplicate entries in {text!r}")
    return out


def sweep_keys(agents: Sequence[str], tasks: Sequence[int], trials: int) -> list[TrialKey]:
    """Trial-major order (trial 0 of every setting first), so a partial sweep covers every
    setting evenly."""
    return [TrialKey(a, n, t) for t in range(trials) for n in tasks for a in agents]


def _check_settings(out: Path, settings: dict[str, Any]) -> dict[str, Any]:
    path = out / "sweep.json"
    if path.exists():
        old = json.loads(path.read_text())
        for k in SETTINGS:
            if k == "trials" and settings[k] >= old.get(k, 0):
                continue  # more trials extend the sweep (the keys are a superset)
            if old.get(k) != settings[k]:
                raise ValueError(
                    f"{path}: {k} = {old.get(k)!r} differs from this run's {settings[k]!r}; "
                    "use another --out or the same settings to resume"
                )
        old["trials"] = settings["trials"]
        return old
    return {**settings, "runs": []}


def _fmt_s(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def run_benchmark(
    env: str,
    agents: Sequence[str],
    tasks: Sequence[int],
    trials: int,
    seed: int,
    motion: str,
    out: Path,
    workers: int | None = None,
    ray: str | None = None,
    machine_reference: Callable[[], float] | None = None,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run (or resume) the sweep into `out`; returns sweep.json's content. Rows already in
    `out/rows` are skipped; every finished trial is written at once."""
    from hap_gym.agents import available_agents
    from hap_gym.config.spec import load_env_spec

    log = log or (lambda m: print(m, file=sys.stderr, flush=True))
    spec = load_env_spec(env)
    known = available_agents()
    bad = [a for a in agents if a not in known]
    if bad:
        raise ValueError(f"--agents: unknown agent(s) {bad}; known: {known}")
    if trials < 1:
        raise ValueError(f"--trials must be >= 1, got {trials}")
    if motion not in ("full", "fast"):
        raise ValueError(f"--motion must be full or fast, got {motion!r}")
    bad_n = [n for n in tasks if not 1 <= n <= spec.tasks.max_tasks]
    if bad_n:
        raise ValueError(f"--tasks: {bad_n} outside 1..{spec.tasks.max_tasks} ({spec.source})")
    settings = {
        "env": spec.name, "agents": list(agents), "tasks": [int(n) for n in tasks],
        "trials": int(trials), "seed": int(seed), "motion": motion,
    }  # fmt: skip
    if ray:
        check_ray_address(ray)  # a HOST:PORT nothing answers at fails before DIR is written
    out.mkdir(parents=True, exist_ok=True)
    (out / "rows").mkdir(exist_ok=True)
    state = _check_settings(out, settings)
    keys = sweep_keys(agents, tasks, trials)
    have = {p.stem for p in (out / "rows").glob("*.json")}
    todo = [k for k in keys if k.row_id not in have]
    log(
        f"benchmark {spec.name}: {len(keys)} trials, {len(keys) - len(todo)} done, "
        f"{len(todo)} to run"
    )
    run: dict[str, Any] = {
        "started_at": time.time(),
        "trials_run": 0,
        "failed": 0,
        "machine_reference_s_start": machine_reference() if machine_reference else None,
    }
    config = SweepConfig(spec.name, motion, max(tasks))
    t0 = time.perf_counter()
    interrupted = False
    executor = None
    # The run's record is in sweep.json from its start and refreshed after every trial, so a run
    # that is killed (SIGKILL, a machine shut down) still counts in the report's wall time.
    run["finished"] = False
    state["runs"].append(run)

    def save_state() -> None:
        run["wall_time_s"] = time.perf_counter() - t0
        write_atomic(out / "sweep.json", json.dumps(state, indent=2))

    save_state()
    try:
        if todo:
            executor = make_executor(config, seed, workers, ray)
            run["executor"] = type(executor).__name__
            run["workers"] = executor.workers
            for i, (key, row) in enumerate(executor.run(todo), 1):
                write_atomic(out / "rows" / f"{key.row_id}.json", json.dumps(row))
                run["trials_run"] = i
                run["failed"] += row["status"] != "ok"
                save_state()
                el = time.perf_counter() - t0
                eta = el / i * (len(todo) - i)
                status = "ok" if row["status"] == "ok" else f"FAILED ({row['error'][:120]})"
                log(
                    f"[{i}/{len(todo)}] {key.agent} {key.tasks} tasks trial {key.trial}: "
                    f"{status}, {row.get('wall_time_s', 0.0):.1f} s | elapsed {_fmt_s(el)}, "
                    f"ETA {_fmt_s(eta)}"
                )
    except KeyboardInterrupt:
        interrupted = True
        log("interrupted: finished rows are kept; run the same command to resume")
    finally:
        if executor is not None:
            executor.close()
        run["interrupted"] = interrupted
        run["finished"] = not interrupted
        run["machine_reference_s_end"] = machine_reference() if machine_reference and todo else None
        save_state()
        n = consolidate(out)
        log(f"{n} rows -> {out / 'rows.parquet'} and rows.csv")
    if interrupted:
        raise KeyboardInterrupt
    return state
