"""hap_gym.experiments: resumable sweeps, the executors (inline, local processes, a two-node Ray
cluster on loopback) giving identical rows, failures recorded, and the report."""

from __future__ import annotations

import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from hap_gym.experiments import sweep as sweep_mod
from hap_gym.experiments.executors import RAY_START
from hap_gym.experiments.store import consolidate, load_rows
from hap_gym.experiments.sweep import parse_list, run_benchmark
from hap_gym.experiments.trial import TrialKey, TrialRunner, deterministic_view, trial_seed

ENV, AGENTS, TASKS = "bookshelf-ur5", ["hap", "robotsp"], [2, 3]


def _quiet(_msg: str) -> None:
    pass


def _run(out: Path, trials: int = 1, **kw) -> dict:
    return run_benchmark(ENV, AGENTS, TASKS, trials, 7, "fast", out, log=_quiet, **kw)


def _views(out: Path) -> dict[str, dict]:
    return {r["row_id"]: deterministic_view(r) for r in load_rows(out)}


@pytest.fixture(scope="module")
def inline_sweep(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("inline")
    _run(out, workers=0)
    return out


def test_trial_seeds_shared_by_agents_and_distinct_per_setting():
    assert trial_seed(0, 10, 3) == trial_seed(0, 10, 3)
    seeds = {trial_seed(0, n, t) for n in (5, 10) for t in range(5)}
    assert len(seeds) == 10
    keys = sweep_mod.sweep_keys(["a", "b"], [5, 10], 2)
    assert keys[:4] == [TrialKey("a", 5, 0), TrialKey("b", 5, 0), TrialKey("a", 10, 0),
                        TrialKey("b", 10, 0)]  # fmt: skip


def test_bad_arguments_name_the_flag(tmp_path):
    with pytest.raises(ValueError, match="--tasks"):
        parse_list("5,,10", "--tasks", int)
    with pytest.raises(ValueError, match="--tasks"):
        parse_list("5,x", "--tasks", int)
    with pytest.raises(ValueError, match="--agents: unknown"):
        run_benchmark(ENV, ["nope"], [2], 1, 0, "fast", tmp_path, log=_quiet)
    with pytest.raises(ValueError, match="--tasks"):
        run_benchmark(ENV, ["hap"], [99], 1, 0, "fast", tmp_path, log=_quiet)


def test_rows_whole_agents_share_task_sets(inline_sweep):
    rows = load_rows(inline_sweep)
    assert len(rows) == len(AGENTS) * len(TASKS)
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    for n in TASKS:
        same = [r for r in rows if r["tasks"] == n]
        assert len({r["seed"] for r in same}) == 1  # one task set per setting, every agent
        for r in same:
            segs = json.loads(r["segments_json"])
            assert (
                len(r["max_jerk"]) == len(r["max_jerk_toppra"]) == sum(s["success"] for s in segs)
            )
            assert r["tasks_done"] + r["tasks_failed"] == n
    import pyarrow.parquet as pq

    t = pq.read_table(inline_sweep / "rows.parquet")
    assert t.num_rows == len(rows) and {"max_jerk", "max_jerk_toppra", "seed"} <= set(
        t.column_names
    )
    assert (inline_sweep / "rows.csv").read_text().count("\n") == len(rows) + 1


def test_rows_carry_the_reset_info(inline_sweep):
    """`resampled_tasks` and the other reset-time fields are the reset info's. The column once
    read the last step's info, which has no such key, and was always 0: sweep seed 7 resamples a
    task at 3 tasks in trial 0 (the env redraws a task without any collision-free IK)."""
    import hap_gym

    rows = {r["row_id"]: r for r in load_rows(inline_sweep)}
    env = hap_gym.make_env(ENV, num_tasks=max(TASKS), max_tasks=max(TASKS), motion="fast")
    try:
        for r in rows.values():
            _, info = env.reset(seed=r["seed"], options={"num_tasks": r["tasks"]})
            for k in ("resampled_tasks", "unreachable_tasks", "candidates_cut", "objects"):
                assert r[k] == info[k], (r["row_id"], k)
            assert r["ik_time_s"] > 0
    finally:
        env.close()
    assert rows[TrialKey("hap", 3, 0).row_id]["resampled_tasks"] > 0


def test_rows_show_the_acting_agents_subspaces(inline_sweep):
    """Segments carry the subspace the agent's own plan gave their task: HAP's match for HAP,
    none for RoboTSP (which has no subspaces), so all its tasks are outside subspaces."""
    for r in load_rows(inline_sweep):
        segs = json.loads(r["segments_json"])
        subs = {s["subspace"] for s in segs if s["task"] >= 0}
        if r["agent"] == "robotsp":
            assert subs == {-1} and r["tasks_outside_subspaces"] == r["tasks"]
            assert r["subspaces_used"] == 0
        else:
            inside = {s["task"] for s in segs if s["task"] >= 0 and s["subspace"] >= 0}
            assert r["tasks_outside_subspaces"] <= r["tasks"] - len(inside)
            assert r["subspaces_used"] == len(subs - {-1}) >= 1
        assert all(s["subspace"] == -1 for s in segs if s["task"] < 0)  # home


def test_resume_skips_finished_rows_and_reruns_missing(inline_sweep, tmp_path):
    out = tmp_path / "resume"
    out.mkdir()
    (out / "rows").mkdir()
    src = sorted((inline_sweep / "rows").glob("*.json"))
    for p in src[:-1]:
        (out / "rows" / p.name).write_text(p.read_text())
    (out / "sweep.json").write_text((inline_sweep / "sweep.json").read_text())
    state = _run(out, workers=0)
    assert state["runs"][-1]["trials_run"] == 1  # only the missing row ran
    assert _views(out) == _views(inline_sweep)
    with pytest.raises(ValueError, match="motion"):
        run_benchmark(ENV, AGENTS, TASKS, 1, 7, "full", out, log=_quiet)


def test_a_killed_runs_record_is_on_disk_after_every_trial(inline_sweep, tmp_path):
    """sweep.json holds the running run's record, refreshed after each trial: a run killed
    between trials (no finally, no except) still counts its trials and wall time. Checked from
    the log line that follows the first trial, before the run ends."""
    out = tmp_path / "killed"
    (out / "rows").mkdir(parents=True)
    src = sorted((inline_sweep / "rows").glob("*.json"))
    for p in src[:-2]:
        (out / "rows" / p.name).write_text(p.read_text())
    seen: list[dict] = []

    def log(msg: str) -> None:
        if msg.startswith("[1/2]"):
            seen.append(json.loads((out / "sweep.json").read_text())["runs"][-1])

    state = run_benchmark(ENV, AGENTS, TASKS, 1, 7, "fast", out, workers=0, log=log)
    assert len(seen) == 1
    assert seen[0]["trials_run"] == 1 and seen[0]["finished"] is False
    assert seen[0]["wall_time_s"] > 0
    final = state["runs"][-1]
    assert final["trials_run"] == 2 and final["finished"] is True
    assert final["wall_time_s"] >= seen[0]["wall_time_s"]
    assert len(json.loads((out / "sweep.json").read_text())["runs"]) == 1
    # The report counts a killed run's time and says that it stopped.
    from hap_gym.experiments.report import write_report

    doc = json.loads((out / "sweep.json").read_text())
    doc["runs"].insert(0, {**seen[0], "wall_time_s": 600.0})
    (out / "sweep.json").write_text(json.dumps(doc))
    text = write_report(out).read_text()
    wall = (600.0 + final["wall_time_s"]) / 60
    assert f"Wall time of the runs: {wall:.1f} min over 2 run(s) (1 stopped before the end)" in text


def test_failing_trial_recorded_and_sweep_goes_on(tmp_path, monkeypatch):
    real = TrialRunner._episode

    def flaky(self, key, seed):
        if key.agent == "robotsp" and key.tasks == 2:
            raise RuntimeError("injected failure")
        return real(self, key, seed)

    monkeypatch.setattr(TrialRunner, "_episode", flaky)
    _run(tmp_path, workers=0)
    rows = {r["row_id"]: r for r in load_rows(tmp_path)}
    assert len(rows) == 4
    bad = rows[TrialKey("robotsp", 2, 0).row_id]
    assert bad["status"] == "failed" and "injected failure" in bad["error"]
    assert sum(r["status"] == "ok" for r in rows.values()) == 3
    assert consolidate(tmp_path) == 4


def test_local_worker_processes_match_inline(inline_sweep, tmp_path):
    _run(tmp_path, workers=2)
    rows = load_rows(tmp_path)
    assert len({r["worker"] for r in rows}) == 2  # two spawned processes
    assert _views(tmp_path) == _views(inline_sweep)


# Ray replaces 127.0.0.1 (and "localhost") by the machine's own address on Linux, to make clusters
# reachable from other machines; another loopback address keeps every node on the loopback device
LOOPBACK = "127.0.0.2"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


class _LoopbackCluster:
    """A head and a worker node started with `ray start --block` in their own process groups
    and temp dirs, with a fresh auth token; stopped by signalling those groups only."""

    def __init__(self) -> None:
        self.ray = str(Path(sys.executable).with_name("ray"))
        self.port = _free_port()
        self.dirs = [
            tempfile.mkdtemp(prefix="rh", dir="/tmp"),
            tempfile.mkdtemp(prefix="rw", dir="/tmp"),
        ]
        token = Path(self.dirs[0]) / "token"
        token.write_text(secrets.token_hex(32))
        self.env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token)}
        self.procs: list[subprocess.Popen] = []

    def _start(self, args: list[str], env: dict, log: Path) -> None:
        self.procs.append(
            subprocess.Popen(
                [self.ray, "start", *args, "--num-cpus=1", "--disable-usage-stats", "--block"],
                env=env,
                stdout=log.open("w"),
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )  # fmt: skip
        )

    def start(self, timeout: float = 120.0) -> str:
        address = f"{LOOPBACK}:{self.port}"
        ip = f"--node-ip-address={LOOPBACK}"
        head = ["--head", f"--port={self.port}", ip, f"--temp-dir={self.dirs[0]}",
                "--include-dashboard=false"]  # fmt: skip
        self._start(head, self.env, Path(self.dirs[0]) / "out.log")
        self._wait_for(1, timeout)
        self._start([f"--address={address}", ip, f"--temp-dir={self.dirs[1]}"], self.env,
                    Path(self.dirs[1]) / "out.log")  # fmt: skip
        self._wait_for(2, timeout)
        return address

    def _wait_for(self, nodes: int, timeout: float) -> None:
        """Until the last node's `ray start --block` says it is up (it registered first)."""
        t0 = time.time()
        log = Path(self.dirs[nodes - 1]) / "out.log"
        while time.time() - t0 < timeout:
            for p in self.procs:
                if p.poll() is not None:
                    logs = [(Path(d) / "out.log").read_text()[-2000:] for d in self.dirs]
                    raise RuntimeError(f"ray start exited ({p.returncode}): {logs}")
            if log.exists() and "block forever" in log.read_text():
                return
            time.sleep(0.5)
        raise TimeoutError(f"ray cluster: node {nodes} not up in {timeout} s")

    def stop(self) -> None:
        """The worker node first, then the head, each by a SIGTERM to its `ray start` alone: a
        node drains through the head's GCS and waits 30 s for it if the GCS is gone (a
        SIGTERM to the head's group stops its GCS first); the rest of a group is killed."""
        for p in reversed(self.procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=40)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)
        for p in self.procs:  # children of the node that outlived it, same group
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def test_ray_without_a_cluster_is_one_line_naming_what_to_start(tmp_path, monkeypatch, capsys):
    """`--ray auto` with no cluster on this machine (Ray's own lookup finds none: no running
    GCS, no address file) and `--ray HOST:PORT` where nothing listens end in one hap-gym line
    that says what to start, before the sweep's folder is written (HOST:PORT) and without
    Ray's traceback; no cluster is started."""
    pytest.importorskip("ray")
    from ray._private import services

    from hap_gym.cli import main

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setattr(services, "_find_address_from_flag", lambda flag: set())
    monkeypatch.setattr(services, "find_bootstrap_address", lambda temp_dir: None)
    services.find_gcs_addresses.cache_clear()
    args = ["benchmark", ENV, "--agents", "greedy", "--tasks", "2", "--trials", "1"]
    args += ["--motion", "fast", "--no-report"]
    assert main([*args, "--out", str(tmp_path / "auto"), "--ray", "auto"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("hap-gym benchmark: error: --ray auto: no running Ray cluster")
    assert "ray start --head" in err[-1] and "ray get-auth-token --generate" in err[-1]
    assert not any("Traceback" in line or "ConnectionError" in line for line in err)
    port = _free_port()  # bound and released: nothing listens there
    out = tmp_path / "address"
    assert main([*args, "--out", str(out), "--ray", f"{LOOPBACK}:{port}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"hap-gym benchmark: error: --ray {LOOPBACK}:{port}: no Ray cluster answers there "
        f"(Connection refused); {RAY_START}, e.g. `ray start --head --port={port}`"
    ]
    assert not out.exists()


def test_ray_two_node_loopback_cluster_matches_local(inline_sweep, tmp_path, monkeypatch):
    pytest.importorskip("ray")
    cluster = _LoopbackCluster()
    try:
        address = cluster.start()
        monkeypatch.setenv("RAY_AUTH_TOKEN_PATH", cluster.env["RAY_AUTH_TOKEN_PATH"])
        from hap_gym.experiments.executors import RayExecutor
        from hap_gym.experiments.trial import SweepConfig

        ex = RayExecutor(SweepConfig(ENV, "fast", max(TASKS)), 7, address)
        try:
            assert ex.workers == 2
            assert len(set(ex.nodes())) == 2  # one actor on each node
            import ray

            ips = {n["NodeManagerAddress"] for n in ray.nodes() if n["Alive"]}
            assert ips == {LOOPBACK}, ips
        finally:
            ex.close()
        _run(tmp_path, ray=address)
        assert _views(tmp_path) == _views(inline_sweep)
    finally:
        cluster.stop()


def test_report_from_rows(inline_sweep, tmp_path):
    from hap_gym.experiments.report import load, summary_table, write_report

    for p in inline_sweep.iterdir():
        if p.is_file():
            (tmp_path / p.name).write_bytes(p.read_bytes())
    md = write_report(tmp_path)
    text = md.read_text()
    assert "Tables I-II" in text and "TOPP-RA 250 Hz: mean ± std" in text
    assert "The paper's jerk ordering, mean" in text and "The paper's jerk ordering, p95" in text
    for name in ("times.png", "success.png", "jerk.png"):
        assert (tmp_path / "report" / name).stat().st_size > 5000
    rows = load(tmp_path)  # from rows.parquet: no rows/ copied
    assert len(rows) == len(load_rows(inline_sweep))
    tab = summary_table(rows)
    hap = tab["hap"]
    jerk = [j for r in rows if r["agent"] == "hap" for j in r["max_jerk"]]
    assert hap["max_jerk_mean"] == pytest.approx(sum(jerk) / len(jerk))
    assert hap["max_jerk_median"] == pytest.approx(float(np.median(jerk)))
    assert hap["max_jerk_p95"] == pytest.approx(float(np.quantile(jerk, 0.95)))
