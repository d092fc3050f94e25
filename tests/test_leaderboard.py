"""The leaderboard: `bench policies` with the normalised score (0 = random, 100 = HAP)."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

import hap_gym
from hap_gym.agents import make as make_agent
from hap_gym.runner import run_episode
from hap_gym.training.bench import bench_policies, straight_split
from hap_gym.training.leaderboard import (
    _drawn_figures,
    _episode_draws,
    paired_differences,
    paired_jerk,
    policies_markdown,
)


def test_normalised_scores_against_independent_runs():
    out = bench_policies("bookshelf-ur5", ["greedy", "hap", "random"], 2, 2, 5, "fast", False)
    env = hap_gym.make_env("bookshelf-ur5", num_tasks=2, motion="fast")
    try:
        ret = {}
        segs = {}
        per_episode = {}
        for a in ("greedy", "hap", "random"):
            agent = make_agent(a, env)
            eps = [run_episode(env, agent, 5 + e) for e in range(2)]
            ret[a] = [e.episode_return for e in eps]
            segs[a] = [s for e in eps for s in e.segments if s["success"]]
            per_episode[a] = [[s["max_jerk"] for s in e.segments if s["success"]] for e in eps]
    finally:
        env.close()
    for a in ("greedy", "hap"):  # the straight / bent split, from the independent runs
        straight = [s["source"] == "straight" for s in segs[a]]
        bent = [s["max_jerk"] for s in segs[a] if s["source"] != "straight"]
        row = out["agents"][a]
        assert row["straight_share"] == pytest.approx(np.mean(straight))
        assert row["bent_max_jerk_mean"] == (pytest.approx(np.mean(bent)) if bent else None)
    lo, hi = np.mean(ret["random"]), np.mean(ret["hap"])
    g = out["agents"]["greedy"]
    assert g["mean_return"] == pytest.approx(np.mean(ret["greedy"]))
    score = 100 * (np.asarray(ret["greedy"]) - lo) / (hi - lo)
    assert g["normalised_score"] == pytest.approx(score.mean())
    assert g["stderr_normalised_score"] == pytest.approx(score.std() / np.sqrt(2))
    assert g["stderr_return"] == pytest.approx(np.std(ret["greedy"]) / np.sqrt(2))
    assert out["agents"]["hap"]["normalised_score"] == pytest.approx(100.0)
    assert out["agents"]["random"]["normalised_score"] == pytest.approx(0.0)
    # the paired difference against HAP (the default reference), from the independent runs
    d = np.asarray(ret["greedy"]) - np.asarray(ret["hap"])
    assert out["paired_references"] == ["hap"]
    assert g["paired"]["hap"]["mean"] == pytest.approx(d.mean())
    assert g["paired"]["hap"]["stderr"] == pytest.approx(d.std(ddof=1) / np.sqrt(2))
    assert out["agents"]["hap"]["paired"] == {}
    # each episode's moves' jerk, from the independent runs; the summary's figures are theirs
    for a in ("greedy", "hap"):
        assert out["agents"][a]["max_jerks"] == per_episode[a]
    pool = np.concatenate(g["max_jerks"])
    assert g["max_jerk_mean"] == pytest.approx(pool.mean())
    assert g["max_jerk_p95"] == pytest.approx(np.quantile(pool, 0.95))
    hap_pool = np.concatenate(out["agents"]["hap"]["max_jerks"])
    jd = g["paired_jerk"]["hap"]["p95"]
    assert jd["difference"] == pytest.approx(np.quantile(pool, 0.95) - np.quantile(hap_pool, 0.95))
    assert jd["low"] <= jd["high"]
    assert out["jerk_bootstrap"] == {"draws": 2000, "seed": 0, "interval": 0.95}
    md = policies_markdown(out)
    assert f"| greedy | {g['mean_return']:.2f} ± {g['stderr_return']:.2f} |" in md
    assert "| agent | mean − hap's | median − hap's | p95 − hap's |" in md
    assert f"{g['normalised_score']:.1f} ± {g['stderr_normalised_score']:.1f} |" in md


def test_motion_settings_reach_the_benchmarks_env_and_are_recorded():
    slow = {"velocity_limit": 0.5}
    out = bench_policies("bookshelf-ur5", ["greedy"], 1, 2, 7, "fast", False, motion_settings=slow)
    env = hap_gym.make_env("bookshelf-ur5", num_tasks=2, motion="fast", motion_settings=slow)
    try:
        assert env.unwrapped.motion_spec.velocity_limit == 0.5
        alone = run_episode(env, make_agent("greedy", env), 7)
    finally:
        env.close()
    base = bench_policies("bookshelf-ur5", ["greedy"], 1, 2, 7, "fast", False)
    g = out["agents"]["greedy"]
    assert out["motion_settings"] == slow and base["motion_settings"] == {}
    assert g["returns"] == [alone.episode_return]
    # every joint at half a rad/s at most: the same tasks take longer than at the robot's limits
    assert g["exec_time_per_task_s"] > 1.5 * base["agents"]["greedy"]["exec_time_per_task_s"]
    # the table says which settings its figures were made with
    assert "fast mode, velocity_limit=0.5, 1 episodes" in policies_markdown(out)
    assert "fast mode, 1 episodes" in policies_markdown(base)


def test_paired_differences_by_hand():
    agents = {
        "ref": {"returns": [-10.0, -20.0, -12.0, -14.0]},
        "a": {"returns": [-9.0, -17.0, -11.0, -11.0]},  # differences 1, 3, 1, 3
        "b": {"returns": [-11.0, -21.0, -13.0, -15.0]},  # every difference -1: no spread
    }
    out = paired_differences(agents, ["ref", "missing"])
    a = out["a"]["ref"]
    assert a["mean"] == pytest.approx(2.0)
    assert a["stderr"] == pytest.approx(np.std([1, 3, 1, 3], ddof=1) / 2)  # 1.1547 / 2
    assert a["z"] == pytest.approx(2.0 / (np.std([1, 3, 1, 3], ddof=1) / 2))
    assert a["percent"] == pytest.approx(100 * 2.0 / 14.0)  # of |mean R_ref| = 14
    assert out["b"]["ref"]["mean"] == pytest.approx(-1.0) and np.isnan(out["b"]["ref"]["z"])
    assert out["ref"] == {} and "missing" not in out["a"]
    with pytest.raises(ValueError, match="a has 2 episode returns, ref 4"):
        paired_differences({"ref": agents["ref"], "a": {"returns": [1.0, 2.0]}}, ["ref"])
    # the table: one column per reference, the reference's own cell empty
    result = {"env": "e", "tasks": 1, "motion": "fast", "episodes": 4, "seed": 0, "agents": {}}
    for name, m in agents.items():
        r = np.asarray(m["returns"])
        result["agents"][name] = {
            "returns": m["returns"], "mean_return": r.mean(), "stderr_return": 0.0,
            "success_rate": 1.0, "exec_time_per_task_s": 1.0, "max_jerk_mean": 1.0,
            "max_jerk_median": 1.0, "max_jerk_p95": 1.0,
        }  # fmt: skip
    md = policies_markdown(result, ["ref"])
    assert "return − ref's, paired (± s.e.) |" in md
    assert "| +2.00 ± 0.58 (+14.3 %, 3.46 s.e.) |" in md
    assert "| -1.00 ± 0.00 (-7.1 %, – s.e.) |" in md
    assert md.splitlines()[4].endswith("| – |")  # the reference's row


def test_paired_jerk_by_hand():
    """The jerk figures against a reference: the point values over the pooled moves, and a
    bootstrap that resamples whole episodes, the same draw for both agents."""
    ref = [[100.0, 300.0], [200.0], [50.0, 400.0, 600.0]]
    low = [[10.0 * j for j in e] for e in ref]  # every move a tenth of the reference's
    same = [list(e) for e in ref]
    agents = {"ref": {"max_jerks": ref}, "low": {"max_jerks": low}, "same": {"max_jerks": same},
              "old": {"returns": [1.0, 2.0, 3.0]}}  # fmt: skip
    out = paired_jerk(agents, ["ref", "missing"], draws=500)
    pool = np.array([100.0, 300.0, 200.0, 50.0, 400.0, 600.0])
    m = out["low"]["ref"]
    for fig, value in (("mean", pool.mean()), ("median", np.median(pool)),
                       ("p95", np.quantile(pool, 0.95))):  # fmt: skip
        assert m[fig]["reference"] == pytest.approx(value)
        assert m[fig]["agent"] == pytest.approx(10.0 * value)
        assert m[fig]["difference"] == pytest.approx(9.0 * value)
        assert m[fig]["ratio"] == pytest.approx(10.0)
        # every draw's pool is ten times the reference's: the difference is always above 0
        assert 0 < m[fig]["low"] <= m[fig]["difference"] * 2 and m[fig]["share_le"] == 0.0
    for fig in ("mean", "median", "p95"):  # the same moves: every draw's difference is 0
        s = out["same"]["ref"][fig]
        assert (s["difference"], s["low"], s["high"], s["share_le"]) == (0.0, 0.0, 0.0, 1.0)
    assert out["ref"] == {} and "old" not in out and "missing" not in out["low"]
    # the seeded draws repeat; another seed draws others
    again = paired_jerk(agents, ["ref"], draws=500)
    assert again["low"]["ref"]["p95"] == m["p95"]
    rng = np.random.default_rng(0)
    many = {n: {"max_jerks": [list(rng.exponential(500, 6)) for _ in range(15)]} for n in "ab"}
    seed0, seed1 = (paired_jerk(many, ["b"], draws=500, seed=k)["a"]["b"]["p95"] for k in (0, 1))
    assert seed0["difference"] == seed1["difference"] and seed0["low"] != seed1["low"]
    with pytest.raises(ValueError, match="low has 3 episodes' moves, ref 2"):
        paired_jerk({"ref": {"max_jerks": ref[:2]}, "low": agents["low"]}, ["ref"])
    with pytest.raises(ValueError, match="draws must be >= 1"):
        paired_jerk(agents, ["ref"], draws=0)
    with pytest.raises(ValueError, match=r"interval must be in \(0, 1\)"):
        paired_jerk(agents, ["ref"], interval=95)


def test_drawn_figures_equal_the_pools_built_by_hand():
    """The bootstrap's figures without building the pools equal np.mean / np.quantile over the
    pools built move by move, with empty episodes and ties among the moves."""
    rng = np.random.default_rng(7)
    eps = [rng.exponential(1000, rng.integers(0, 9)).round(-2) for _ in range(12)]
    eps[2] = np.zeros(0)
    counts = _episode_draws(12, 300, 3)
    assert counts.shape == (300, 12) and (counts.sum(axis=1) == 12).all()
    got = _drawn_figures(eps, counts)
    for row, c in zip(got, counts, strict=True):
        pool = np.concatenate([np.repeat(e, k) for e, k in zip(eps, c, strict=True)])
        want = [pool.mean(), *np.quantile(pool, [0.5, 0.95])] if pool.size else [np.nan] * 3
        np.testing.assert_allclose(row, want, rtol=1e-12, atol=1e-9)
    empty = _drawn_figures([np.zeros(0), np.zeros(0)], _episode_draws(2, 4, 0))
    assert np.isnan(empty).all()


def test_the_table_shows_the_jerk_intervals():
    agents = {
        name: {"returns": [-1.0, -2.0, -3.0], "mean_return": -2.0, "stderr_return": 0.5,
               "success_rate": 1.0, "exec_time_per_task_s": 1.0, "max_jerk_mean": 1.0,
               "max_jerk_median": 1.0, "max_jerk_p95": 1.0, "max_jerks": jerks}
        for name, jerks in (("hap", [[100.0], [200.0], [300.0]]),
                            ("pol", [[1100.0], [1200.0], [1300.0]]))
    }  # fmt: skip
    result = {"env": "e", "tasks": 1, "motion": "fast", "episodes": 3, "seed": 0,
              "paired_references": ["hap"], "agents": agents}  # fmt: skip
    md = policies_markdown(result)
    assert "| agent | mean − hap's | median − hap's | p95 − hap's |" in md
    assert (
        "| pol | +1,000 [+1,000, +1,000] | +1,000 [+1,000, +1,000] | +1,000 [+1,000, +1,000] |"
        in md
    )
    assert "| hap | – | – | – |" in md
    del agents["pol"]["max_jerks"]  # a run saved before the moves were: no jerk table
    assert "mean − hap's" not in policies_markdown(result)


def test_cli_renders_a_saved_run(tmp_path):
    from hap_gym.cli import main

    out = bench_policies("bookshelf-ur5", ["greedy", "hap", "random"], 2, 2, 5, "fast", False)
    f = tmp_path / "run.json"
    f.write_text(json.dumps(out))
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(
            ["bench", "policies", "bookshelf-ur5", "--load", str(f), "--markdown",
             "--paired", "hap,greedy"]
        )  # fmt: skip
    assert code == 0
    assert buf.getvalue() == policies_markdown(out, ["hap", "greedy"]) + "\n"
    assert "return − greedy's, paired" in buf.getvalue()
    # and in a fresh interpreter, without importing the simulator (or the training stack)
    from light_cli import run_fresh

    code, heavy, stdout = run_fresh(
        ["bench", "policies", "bookshelf-ur5", "--load", str(f), "--markdown"]
    )
    assert (code, heavy) == (0, [])
    assert stdout.startswith(policies_markdown(out, ["hap"]))


def test_straight_split_by_hand():
    """The share of straight-line moves and the bent moves' jerk, over successful moves with a
    jerk; a failed move and a move without a jerk count in neither."""
    ok = [
        [{"success": True, "source": "straight", "max_jerk": 0.0},
         {"success": True, "source": "optimizer", "max_jerk": 100.0},
         {"success": False, "source": "optimizer", "max_jerk": float("nan")}],
        [{"success": True, "source": "fallback+optimizer", "max_jerk": 300.0},
         {"success": True, "source": "optimizer", "max_jerk": float("nan")},
         {"success": True, "source": "straight", "max_jerk": 0.0}],
    ]  # fmt: skip
    out = straight_split(ok)
    assert out["straight_share"] == pytest.approx(0.5)
    assert out["bent_max_jerk_mean"] == pytest.approx(200.0)
    assert out["bent_max_jerk_median"] == pytest.approx(200.0)
    assert out["bent_max_jerk_p95"] == pytest.approx(290.0)
    only_straight = straight_split([[{"success": True, "source": "straight", "max_jerk": 0.0}]])
    assert only_straight == {
        "straight_share": 1.0,
        "bent_max_jerk_mean": None,
        "bent_max_jerk_median": None,
        "bent_max_jerk_p95": None,
    }
    assert straight_split([[]])["straight_share"] is None
