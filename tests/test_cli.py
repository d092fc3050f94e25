"""The command line: each command's JSON carries the fields its issue names."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hap_gym.cli import main
from hap_gym.config.spec import load_env_spec
from hap_gym.scene.taskspace import grid_poses


def _json(capsys, argv: list[str]) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_decompose_json_fields(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("HAP_GYM_CACHE", str(tmp_path / "cache"))  # a cold cache, every run
    spec = load_env_spec("bookshelf-ur5")
    P = grid_poses(spec)
    pos = P[:, :3, 3]
    poses = tmp_path / "poses.npy"
    np.save(poses, P[(pos[:, 1] < 0.0) & (pos[:, 2] < 0.55)])
    out = tmp_path / "dec.npz"
    argv = [
        "decompose",
        "bookshelf-ur5",
        "--poses",
        str(poses),
        "--set",
        "max_subspaces=2",
        "--out",
        str(out),
        "--plot",
        str(tmp_path / "dec.png"),
        "--json",
    ]
    assert main(argv) == 0
    cold = capsys.readouterr()
    d = json.loads(cold.out)
    assert "computing the HAP decomposition" in cold.err  # a cold run says what it does
    for key in (
        "n_poses",
        "n_valid",
        "n_edges",
        "subspaces",
        "coverage",
        "gha_violations",
        "seconds",
        "cache",
    ):
        assert key in d
    assert d["gha_violations"] == 0 and d["cache"] == "miss" and 1 <= len(d["subspaces"]) <= 2
    assert out.exists() and (tmp_path / "dec.png").stat().st_size > 10_000
    assert main(argv) == 0
    hit = capsys.readouterr()
    assert json.loads(hit.out)["cache"] == "hit"
    assert "subspaces" not in hit.err and "computing" not in hit.err  # no bar, no status
    np.load(out, allow_pickle=False)


def _sequence_trials(tasks: list[int], seed: int = 0) -> dict[str, dict[int, dict]]:
    """An independent run of `bench sequence`'s trials (one per task count): the same seeded
    task sets, each method's plan of them, its tour cost, unreachable tasks and subspaces."""
    from hap_gym.agents.planners import make_sequencer
    from hap_gym.envs.bookshelf import BookshelfEnv
    from hap_gym.hap.offline import run_decomposition
    from hap_gym.scene.taskspace import sample_objects, sample_tasks

    spec = load_env_spec("bookshelf-ur5")
    dec, _ = run_decomposition(spec)
    methods = ("hap", "robotsp", "cluster-rtsp", "greedy")
    seqs = {m: make_sequencer(m, dec) for m in methods}
    out: dict[str, dict[int, dict]] = {m: {} for m in methods}
    with BookshelfEnv(spec, num_tasks=max(tasks), decomposition=dec) as env:
        for M in tasks:
            rng = np.random.default_rng([seed, M, 0])
            objects = sample_objects(spec, rng)
            poses = sample_tasks(spec, M, rng)
            _, info = env.reset(options={"poses": poses, "objects": objects, "num_tasks": M})
            problem, _ = env.problem()
            for m, seq in seqs.items():
                plan = seq.plan(problem)
                out[m][M] = {
                    "tour_cost_median": plan.tour_cost(env.q_home),
                    "unreachable_tasks": len(info["unreachable_tasks"]) + len(plan.unreachable),
                    "subspaces_used_mean": float(plan.subspaces_used),
                }
    return out


def test_bench_sequence_json(capsys):
    """Each method's figures per task count are those of an independent run of the same seeded
    trials (one each: the median is the trial's value); over both counts, their median."""
    d = _json(
        capsys, ["bench", "sequence", "bookshelf-ur5", "--tasks", "4,6", "--trials", "1", "--json"]
    )
    assert set(d["methods"]) == {"hap", "robotsp", "cluster-rtsp", "greedy"}
    expected = _sequence_trials([4, 6])
    for name, m in d["methods"].items():
        assert {"sequencing_time_median_s", "tour_cost_median", "unreachable_tasks"} <= set(m)
        assert set(m["by_tasks"]) == {"4", "6"}
        for M in (4, 6):
            mine = {k: m["by_tasks"][str(M)][k] for k in expected[name][M]}
            assert mine == pytest.approx(expected[name][M], rel=1e-12), (name, M)
            assert m["by_tasks"][str(M)]["trials"] == 1
        costs = [expected[name][M]["tour_cost_median"] for M in (4, 6)]
        assert m["tour_cost_median"] == pytest.approx(float(np.median(costs)), rel=1e-12)
        assert m["unreachable_tasks"] == sum(expected[name][M]["unreachable_tasks"] for M in (4, 6))
        assert m["sequencing_time_median_s"] > 0
    assert d["methods"]["hap"]["subspaces_used_mean"] >= 1  # HAP plans through its subspaces
    assert 0 < d["machine_reference_s"] < 60


def test_poses_lattice_round_trips_into_decompose_input(tmp_path, capsys):
    from hap_gym.cli.inputs import load_user_poses

    out = tmp_path / "lattice.npy"
    assert main(["poses", "bookshelf-ur5", "--out", str(out)]) == 0
    P = load_user_poses(out)
    assert P.shape == (7 * 15 * 17, 4, 4)
    spacing = np.diff(np.unique(P[:, 2, 3]))
    assert np.allclose(spacing, 0.05)
    with pytest.raises(SystemExit) as e:
        main(["poses", "bookshelf-ur5", "--spacing", "0", "--out", str(out)])
    assert e.value.code == 2 and "--spacing: must be a number > 0" in capsys.readouterr().err


def test_bench_motion_json_plans_only_goals_reachable_from_home(capsys):
    d = _json(capsys, ["bench", "motion", "bookshelf-ur5", "--pairs", "3", "--json"])
    assert d["segments"] == 3 and d["goals"] == "reachable"
    # the first goal and every planned goal were tested; replacements come from failed tests
    assert d["goals_tested_for_reachability"] >= d["segments"] + 1
    assert d["goals_replaced_by_another_candidate"] <= d["goals_unreachable_from_home"]
    assert d["all_trajectories_validated"] is True
    failed = sum(d["failure_reasons"].values())
    assert d["success_rate"] == (d["segments"] - failed) / d["segments"]
    # measured at seed 0 (2026-12-21, on this code and on the lead's optimiser settings of that
    # day: the same on both): four goals tested, all reachable, every move planned by the
    # optimiser without the fallback
    assert (d["goals_tested_for_reachability"], d["goals_unreachable_from_home"]) == (4, 0)
    assert d["success_rate"] == d["optimizer_success_rate"] == 1.0 and d["fallback_rate"] == 0.0
    assert d["failure_reasons"] == {} and d["roadmap_seeded_segments"] == 0
    assert 0 < d["planning_time_median_s"] <= 60


def test_bench_motion_goals_any_tests_nothing(capsys):
    d = _json(
        capsys,
        ["bench", "motion", "bookshelf-ur5", "--pairs", "2", "--goals", "any", "--json"],
    )
    assert d["segments"] == 2 and d["goals_tested_for_reachability"] == 0


def test_bench_motion_rejects_unknown_goal_kind():
    from hap_gym.bench import bench_motion

    with pytest.raises(ValueError, match="--goals"):
        bench_motion("bookshelf-ur5", 1, goals="nearest")


def test_compare_json_and_trace(tmp_path, capsys):
    rrd = tmp_path / "cmp.rrd"
    d = _json(
        capsys,
        [
            "compare",
            "bookshelf-ur5",
            "--agents",
            "hap,greedy",
            "--episodes",
            "1",
            "--tasks",
            "2",
            "--seed",
            "3",
            "--motion",
            "fast",
            "--rrd",
            str(rrd),
            "--json",
        ],
    )
    assert (d["env"], d["episodes"], d["tasks"], d["seed"]) == ("bookshelf-ur5", 1, 2, 3)
    rows = _rrd_rows_per_entity(rrd)
    for name in ("hap", "greedy"):
        m = d["agents"][name]
        for key in (
            "success_rate",
            "motion_planning_time_s",
            "exec_time_per_task_s",
            "max_jerk_mean",
            "max_jerk_std",
            "sequencing_time_s",
            "subspaces_used",
        ):
            assert key in m
        direct = _direct_episode(name, seed=3, tasks=2)
        for key, value in direct.items():
            assert m[key] == pytest.approx(value, rel=1e-9, nan_ok=True), (name, key)
        assert m["motion_planning_time_s"] > 0 and m["sequencing_time_s"] >= 0
        # the trace holds this episode: one reward row per step, a start and an end event
        assert rows[f"/{name}/metrics/reward"] == direct["segments"]
        assert rows[f"/{name}/events"] == direct["segments"] + 2


def _direct_episode(agent: str, seed: int, tasks: int) -> dict:
    """One episode of `agent` run directly on the env (an independent run of what `compare`
    summarises): its success rate, segment counts, return, execution time per task and max jerk
    figures, and the agent's subspaces."""
    import gymnasium as gym

    import hap_gym  # noqa: F401  (registers the envs)
    from hap_gym.agents import make as make_agent

    env = gym.make("hap_gym/Bookshelf-UR5-v0", num_tasks=tasks, motion="fast")
    try:
        obs, info = env.reset(seed=seed)
        a = make_agent(agent, env)
        a.reset(obs, info)
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, info = env.step(a.act(obs, info))
            total, done = total + r, term or trunc
        m = info["metrics"]
        jerk = np.array(m["max_jerk"], dtype=float)
        jerk = jerk[np.isfinite(jerk)]
        return {
            "success_rate": m["tasks_done"] / tasks,
            "segments": m["segments"],
            "failed_segments": m["failed_segments"],
            "fallback_segments": m["fallback_segments"],
            "mean_return": total,
            "exec_time_per_task_s": m["exec_time_per_task_s"],
            "max_jerk_mean": float(jerk.mean()) if len(jerk) else float("nan"),
            "subspaces_used": float(a.subspaces_used),
        }
    finally:
        env.close()


def _rrd_rows_per_entity(path: Path) -> dict[str, int]:
    """Rows logged on the `step` timeline per entity of a `.rrd`."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for ch in RrdReader(path).store().stream():
        if "step" in ch.timeline_names:
            rows[ch.entity_path] = rows.get(ch.entity_path, 0) + ch.to_record_batch().num_rows
    return rows


def test_bad_arguments_exit_2(capsys):
    assert main(["decompose", "no-such-env"]) == 2
    assert "unknown environment" in capsys.readouterr().err
    assert main(["decompose", "bookshelf-ur5", "--set", "epsilonn=1"]) == 2
    assert "epsilonn" in capsys.readouterr().err
    bench = ["bench", "policies", "bookshelf-ur5", "--agents", "random", "--motion-set"]
    assert main([*bench, "fallback_max_checks=0"]) == 2
    assert "argument --motion-set: motion.fallback_max_checks" in capsys.readouterr().err
    assert main([*bench, "velocity_limitt=1"]) == 2
    assert "motion.velocity_limitt: Extra inputs" in capsys.readouterr().err


def test_rollout_takes_an_env_file_by_path(tmp_path, capsys):
    """A copy of an env file anywhere runs like its name (the issue's `rollout my-shelf.yaml`),
    and the printed viewer command names an existing program."""
    import shlex

    from hap_gym.util.paths import envs_dir

    path = tmp_path / "my-shelf.yaml"
    path.write_text((envs_dir() / "bookshelf-ur5.yaml").read_text())
    rrd = tmp_path / "runs" / "r.rrd"
    argv = ["rollout", str(path), "--agent", "greedy", "--episodes", "1", "--tasks", "2"]
    assert main([*argv, "--motion", "fast", "--seed", "1", "--rrd", str(rrd)]) == 0
    out = capsys.readouterr().out
    # its folder was created, and it holds the episode the same env gives by its name
    steps = _direct_episode("greedy", seed=1, tasks=2)["segments"]
    assert _rrd_rows_per_entity(rrd)["/greedy/events"] == steps + 2
    cmd = shlex.split(out.rsplit("open it with: ", 1)[1].rstrip(")\n "))
    assert Path(cmd[0]).is_file() and cmd[-1] == str(rrd)


TASK_PARSERS = [
    ["rollout", "{env}", "--agent", "greedy"],
    ["compare", "{env}", "--agents", "greedy"],
    ["bench", "step", "{env}"],
    ["bench", "policies", "{env}"],
    ["bench", "train", "{env}"],
    ["train", "{env}", "--out", "{out}"],
]


def test_tasks_default_to_the_envs_default_tasks(tmp_path, capsys):
    """Without --tasks every command runs the env's `tasks.default_tasks` (an env file that says
    2 runs 2), and its --help says so."""
    import yaml

    from hap_gym.cli import build_parser
    from hap_gym.util.paths import envs_dir

    raw = yaml.safe_load((envs_dir() / "bookshelf-ur5.yaml").read_text())
    raw["tasks"]["default_tasks"] = 2
    path = tmp_path / "two-tasks.yaml"
    path.write_text(yaml.safe_dump(raw))
    for template in TASK_PARSERS:
        argv = [a.format(env=path, out=tmp_path / "pol") for a in template]
        args = build_parser().parse_args(argv)
        assert args.tasks is None, argv
        args.check(args)
        assert (args.settings.tasks if argv[0] == "train" else args.tasks) == 2, argv
        args = build_parser().parse_args([*argv, "--tasks", "3"])
        args.check(args)
        assert (args.settings.tasks if argv[0] == "train" else args.tasks) == 3, argv
        with pytest.raises(SystemExit):
            build_parser().parse_args([*argv[: 3 if argv[0] == "bench" else 2], "--help"])
        assert "tasks.default_tasks" in " ".join(capsys.readouterr().out.split())
    argv = ["rollout", str(path), "--agent", "greedy", "--episodes", "1", "--motion", "fast"]
    d = _json(capsys, [*argv, "--json"])
    assert d["tasks"] == 2 and d["agents"]["greedy"]["episodes"] == 1


def test_bench_soak_cli_accounts_for_every_task(capsys):
    """`bench soak`: every task of every episode ends done or failed (random actions on a short
    run), no crash, and the bodies the world holds come back to its scene's."""
    from hap_gym.cli import main

    assert (
        main(["bench", "soak", "bookshelf-ur5", "--episodes", "6", "--tasks", "2", "--json"]) == 0
    )
    r = json.loads(capsys.readouterr().out)
    assert r["crashes"] == 0 and r["tasks_lost"] == 0 and r["pending_tasks_at_end"] == 0
    assert r["tasks_done"] + r["tasks_failed"] == 6 * 2
    assert r["steps"] >= 6 and r["bodies_end"] <= r["bodies_max"]
