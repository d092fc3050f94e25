"""Where trials run: one interface, three engines, the same `TrialRunner` in each.

- `InlineExecutor`: in this process (tests, debugging).
- `LocalExecutor`: `concurrent.futures.ProcessPoolExecutor` with spawned worker processes; each
  worker builds one `TrialRunner` (its own env and PyBullet client) in its initializer.
- `RayExecutor`: one Ray actor per worker, each holding a `TrialRunner`, fed by
  `ray.util.ActorPool` (on `ray.init(address)`; "auto" joins a running cluster).

`run(keys)` yields `(key, row)` as trials finish, in any order. A worker process that dies
(e.g. a crash in native code) yields failed rows for its trials and the pool is rebuilt.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, Protocol

from hap_gym.experiments.trial import SweepConfig, TrialKey, TrialRunner

Result = tuple[TrialKey, dict[str, Any]]


class Executor(Protocol):
    workers: int

    def run(self, keys: Iterable[TrialKey]) -> Iterator[Result]: ...

    def close(self) -> None: ...


def _failed_row(key: TrialKey, config: SweepConfig, seed: int, error: str) -> dict[str, Any]:
    from hap_gym.experiments.trial import trial_seed

    return {
        "agent": key.agent,
        "tasks": key.tasks,
        "trial": key.trial,
        "row_id": key.row_id,
        "env": config.env,
        "motion": config.motion,
        "sweep_seed": seed,
        "seed": trial_seed(seed, key.tasks, key.trial),
        "status": "failed",
        "error": error,
    }


class InlineExecutor:
    """Trials one after another in this process."""

    workers = 1

    def __init__(self, config: SweepConfig, seed: int) -> None:
        self.runner, self.seed = TrialRunner(config), seed

    def run(self, keys: Iterable[TrialKey]) -> Iterator[Result]:
        for k in keys:
            yield k, self.runner.run(k, self.seed)

    def close(self) -> None:
        self.runner.close()


_RUNNER: TrialRunner | None = None


def _init_worker(config: SweepConfig) -> None:
    global _RUNNER
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _RUNNER = TrialRunner(config)


def _run_in_worker(key: TrialKey, seed: int) -> dict[str, Any]:
    assert _RUNNER is not None, "worker not initialised"
    return _RUNNER.run(key, seed)


class LocalExecutor:
    """`workers` spawned processes, each with its own env, reused across its trials."""

    def __init__(self, config: SweepConfig, seed: int, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"--workers must be >= 1, got {workers}")
        self.config, self.seed, self.workers = config, seed, workers
        self._pool = self._new_pool()

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(
            self.workers,
            mp_context=mp.get_context("spawn"),
            initializer=_init_worker,
            initargs=(self.config,),
        )

    def run(self, keys: Iterable[TrialKey]) -> Iterator[Result]:
        todo = list(keys)
        while todo:
            # at most 2 trials queued per worker, so a crash loses little and order stays useful
            pending: dict[cf.Future, TrialKey] = {}
            broken = False
            while (todo or pending) and not broken:
                while todo and len(pending) < 2 * self.workers:
                    k = todo.pop(0)
                    pending[self._pool.submit(_run_in_worker, k, self.seed)] = k
                done, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                for f in done:
                    k = pending.pop(f)
                    try:
                        yield k, f.result()
                    except cf.process.BrokenProcessPool as e:
                        broken = True
                        yield k, _failed_row(k, self.config, self.seed, f"worker died: {e}")
            if broken:
                for k in pending.values():
                    yield k, _failed_row(k, self.config, self.seed, "worker pool broke")
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = self._new_pool()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayClusterError(ValueError):
    """`--ray` names no cluster this machine can join (the CLI prints it as one line)."""


#: how a cluster for `--ray` is started (the README's "Results" has the whole recipe)
RAY_START = (
    "start one with `ray get-auth-token --generate` (once: Ray's auth token in "
    "~/.ray/auth_token) and `ray start --head` (the project's .venv/bin/ray)"
)


def _host_port(address: str) -> tuple[str, int] | None:
    """(host, port) of `[ray://]HOST:PORT`, or None for any other form."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not (sep and host and port.isdigit()):
        return None
    return host.strip("[]"), int(port)


def check_ray_address(address: str, timeout_s: float = 3.0) -> None:
    """Fail at once, naming what to start, where `ray.init` would not: for HOST:PORT, that
    something listens there (ray.init retries an unanswered address for minutes); "auto" is
    left to Ray, which finds local clusters or fails at once."""
    import socket

    if address == "auto":
        return
    hp = _host_port(address)
    if hp is None:
        raise RayClusterError(f"--ray must be auto or HOST:PORT (a Ray head node), got {address!r}")
    try:
        socket.create_connection(hp, timeout=timeout_s).close()
    except OSError as e:
        raise RayClusterError(
            f"--ray {address}: no Ray cluster answers there ({e.strerror or e}); {RAY_START}, "
            f"e.g. `ray start --head --port={hp[1]}`"
        ) from None


def _ray_connect_hint(address: str, e: ConnectionError) -> str:
    """One line for a failed `ray.init`: what is missing and what to start or copy."""
    first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    if "token" in first.lower():
        return (
            f"--ray {address}: the cluster needs Ray's auth token and this machine has none that "
            "matches: copy the head node's `ray get-auth-token` output to ~/.ray/auth_token "
            "(or point RAY_AUTH_TOKEN_PATH at a file holding it)"
        )
    if address == "auto":
        return f"--ray auto: no running Ray cluster found on this machine; {RAY_START}"
    return f"--ray {address}: could not join the Ray cluster: {first}"


class RayExecutor:
    """Trials as calls on Ray actors (one `TrialRunner` each) on the cluster at `address`."""

    def __init__(
        self, config: SweepConfig, seed: int, address: str, workers: int | None = None
    ) -> None:
        try:
            import ray
            from ray.util import ActorPool
        except ImportError as e:  # the `ray` extra
            raise ValueError(f"--ray needs the ray extra (pip install 'hap-gym[ray]'): {e}") from e
        self.config, self.seed = config, seed
        package_root = str(Path(__file__).resolve().parents[2])
        env_vars = {"PYTHONPATH": package_root, "OMP_NUM_THREADS": "1"}
        if "HAP_GYM_CACHE" in os.environ:
            env_vars["HAP_GYM_CACHE"] = os.environ["HAP_GYM_CACHE"]
        self._owns_ray = not ray.is_initialized()
        if self._owns_ray:
            check_ray_address(address)
            try:
                ray.init(
                    address=address,
                    runtime_env={"env_vars": env_vars},
                    log_to_driver=False,
                    logging_level="WARNING",
                )
            except ConnectionError as e:  # Ray's AuthenticationError is one too
                raise RayClusterError(_ray_connect_hint(address, e)) from None
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = int(workers or max(1, cpus))
        actor_cls = ray.remote(num_cpus=1)(_RayTrialActor)
        self._actors = [actor_cls.remote(config) for _ in range(self.workers)]
        self._pool = ActorPool(self._actors)

    def run(self, keys: Iterable[TrialKey]) -> Iterator[Result]:
        keys = list(keys)
        seed = self.seed
        results = self._pool.map_unordered(lambda a, k: a.run.remote(k, seed), keys)
        for row in results:
            yield _key_of(row), row

    def nodes(self) -> list[str]:
        """Node ids the actors run on (for the loopback-cluster test)."""
        import ray

        return ray.get([a.node.remote() for a in self._actors])

    def close(self) -> None:
        import ray

        for a in self._actors:
            ray.kill(a)
        if self._owns_ray:
            ray.shutdown()


class _RayTrialActor:
    def __init__(self, config: SweepConfig) -> None:
        self.runner = TrialRunner(config)

    def run(self, key: TrialKey, seed: int) -> dict[str, Any]:
        return self.runner.run(key, seed)

    def node(self) -> str:
        import ray

        return ray.get_runtime_context().get_node_id()


def _key_of(row: dict[str, Any]) -> TrialKey:
    return TrialKey(row["agent"], int(row["tasks"]), int(row["trial"]))


def make_executor(
    config: SweepConfig, seed: int, workers: int | None, ray_address: str | None
) -> Executor:
    """`--ray ADDRESS|auto`: Ray; `--workers 0`: inline; else local processes (default 2)."""
    if ray_address:
        return RayExecutor(config, seed, ray_address, workers)
    if workers == 0:
        return InlineExecutor(config, seed)
    return LocalExecutor(config, seed, workers or min(2, os.cpu_count() or 1))
