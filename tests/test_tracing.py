"""Rerun traces: a comparison `.rrd` read back with Rerun's own loader, and the link geometry."""

from __future__ import annotations

from collections import defaultdict

import gymnasium as gym
import numpy as np
import pytest
from rerun.chunk import RrdReader
from scipy.spatial.transform import Rotation

import hap_gym  # noqa: F401  (registers the envs)
from hap_gym.agents import make as make_agent
from hap_gym.rollout import record_comparison
from hap_gym.viz.trace import (
    PLOTTED_METRICS,
    STEP_METRICS,
    LinkFrames,
    Shape,
    TraceWrapper,
    link_geometry,
    shape_archetypes,
)

AGENTS = ["hap", "greedy"]


@pytest.fixture(scope="module")
def env():
    e = gym.make("hap_gym/Bookshelf-UR5-v0", num_tasks=3, motion="fast")
    yield e
    e.close()


@pytest.fixture(scope="module")
def trace(env, tmp_path_factory):
    path = tmp_path_factory.mktemp("trace") / "cmp.rrd"
    results = record_comparison(env, AGENTS, episodes=1, tasks=3, seed=0, path=path)
    return path, results


def _chunks(path):
    """entity path -> list of (static, {timeline: values}) per chunk of the recording."""
    out = defaultdict(list)
    for ch in RrdReader(path).store().stream():
        batch = ch.to_record_batch()
        times = {t: batch.column(t).to_pylist() for t in ch.timeline_names}
        out[ch.entity_path].append((ch.is_static, times))
    return out


def test_comparison_results(trace):
    _, results = trace
    assert set(results) == set(AGENTS)
    for name in AGENTS:
        (ep,) = results[name]
        assert ep["seed"] == 0 and ep["tasks"] == 3
        assert ep["steps"] == ep["segments"] >= 1
        assert ep["sequencing_time_s"] > 0
        assert {"planning_success_rate", "exec_time_per_task_s", "max_jerk"} <= set(ep)


def test_trace_entities(trace, env):
    path, results = trace
    chunks = _chunks(path)
    links = set(link_geometry(env.unwrapped.world))
    assert {"base_link", "shoulder_link", "tool0"} <= links
    for name in AGENTS:
        r = f"/{name}"
        expected = {
            f"{r}/shelf",
            f"{r}/objects/boxes",
            f"{r}/objects/cylinders",
            f"{r}/tasks/status",
            f"{r}/tasks/subspace",
            f"{r}/segments/0/seed",
            f"{r}/episode/sequencing_time_s",
            *(f"{r}/robot/{link}" for link in links),
            *(f"{r}/metrics/{m}" for m in STEP_METRICS),
        }
        missing = expected - set(chunks)
        assert not missing, f"missing entities: {sorted(missing)}"
        assert all(static for static, _ in chunks[f"{r}/shelf"])
        n = results[name][0]["steps"]
        assert sum(f"{r}/segments/{i}/seed" in chunks for i in range(n + 1)) == n
        done = results[name][0]["segments"] - results[name][0]["failed_segments"]
        assert sum(f"{r}/segments/{i}/path" in chunks for i in range(n + 1)) == done


def test_step_timeline_has_one_row_per_step(trace):
    path, results = trace
    chunks = _chunks(path)
    for name in AGENTS:
        n = results[name][0]["steps"]
        for m in STEP_METRICS:
            steps = sorted(
                s for static, t in chunks[f"/{name}/metrics/{m}"] if not static for s in t["step"]
            )
            assert steps == list(range(1, n + 1)), (name, m, steps)


def test_robot_plays_back_on_traj_time(trace):
    path, results = trace
    chunks = _chunks(path)
    for name in AGENTS:
        times = [
            t
            for static, tl in chunks[f"/{name}/robot/tool0"]
            if not static
            for t in tl["traj_time"]
        ]
        assert len(set(times)) > 2  # reset pose plus sampled motion
        exec_total = results[name][0]["exec_time_s"]
        assert max(times).total_seconds() == pytest.approx(exec_total, abs=1e-6)


def test_blueprint_overlays_agents(trace):
    """One 3D view per agent root, and one time series per plotted metric over all agents."""
    path, _ = trace
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1
    (bp,) = reader.blueprints()
    views: dict[str, dict[str, list]] = defaultdict(dict)
    for ch in reader.store(store=bp).stream():
        batch = ch.to_record_batch()
        view = ch.entity_path.removesuffix("/ViewContents")
        for col in batch.schema.names:
            if col.startswith(("ViewBlueprint:", "ViewContents:")):
                views[view][col.split(":")[1]] = batch.column(col).to_pylist()[-1]
    kind = {v: d["class_identifier"][0] for v, d in views.items() if "class_identifier" in d}
    spatial = {views[v]["space_origin"][0] for v, k in kind.items() if k == "3D"}
    assert spatial == {f"/{a}" for a in AGENTS}
    series = {
        views[v]["display_name"][0]: set(views[v]["query"])
        for v, k in kind.items()
        if k == "TimeSeries"
    }
    assert set(series) == set(PLOTTED_METRICS)
    for m, query in series.items():
        assert query == {f"+ /{a}/metrics/{m}" for a in AGENTS}


def test_episodes_start_together(env, tmp_path):
    """Over several episodes every agent's reset is logged at the same step and traj_time."""
    path = tmp_path / "two.rrd"
    results = record_comparison(env, AGENTS, episodes=2, tasks=2, seed=5, path=path)
    chunks = _chunks(path)
    first = [results[a][0] for a in AGENTS]
    s0 = max(ep["steps"] for ep in first) + 1
    t0 = max(ep["exec_time_s"] for ep in first)
    for name in AGENTS:
        resets = sorted(
            (s, t.total_seconds())
            for static, tl in chunks[f"/{name}/tasks/subspace"]
            if not static
            for s, t in zip(tl["step"], tl["traj_time"], strict=True)
        )
        assert [s for s, _ in resets] == [0, s0]
        assert resets[1][1] == pytest.approx(t0, abs=1e-6)
        steps = sorted(
            s for static, tl in chunks[f"/{name}/metrics/reward"] if not static for s in tl["step"]
        )
        n1, n2 = (ep["steps"] for ep in results[name])
        assert steps == list(range(1, n1 + 1)) + list(range(s0 + 1, s0 + n2 + 1))


def test_wrapper_is_transparent(env, tmp_path):
    import rerun as rr

    rec = rr.RecordingStream(application_id="hap-gym-test", recording_id="transparent")
    rec.save(tmp_path / "one.rrd")
    w = TraceWrapper(env, rec, root="solo", samples_per_segment=5)
    obs, info = w.reset(seed=3)
    assert set(obs) == set(env.observation_space.spaces)
    agent = make_agent("greedy", w)
    agent.reset(obs, info)
    obs, reward, term, trunc, info = w.step(agent.act(obs, info))
    assert "segment" in info and w.unwrapped.last_trajectory is not None
    assert w.steps_logged == 1 and w.step_index == 1
    rec.flush()
    rec.disconnect()
    chunks = _chunks(tmp_path / "one.rrd")
    rows = [s for static, t in chunks["/solo/robot/tool0"] if not static for s in t["step"]]
    # subsampled to samples_per_segment; a failed segment has no motion to log
    n_q = len(w.unwrapped.last_trajectory["Q"]) if info["segment"]["success"] else 0
    assert rows.count(1) == min(5, n_q)


def test_task_subspaces(env):
    env.reset(seed=1)
    sub = env.unwrapped.task_subspaces()
    assert sub.shape == (3,) and sub.dtype.kind == "i"
    assert (sub >= -1).all() and (sub < env.unwrapped.decomposition.n_subspaces).all()


@pytest.mark.parametrize("world_fixture", ["ur5_world", "sawyer_world"])
def test_link_frames_match_pybullet(world_fixture, request):
    world = request.getfixturevalue(world_fixture)
    frames = LinkFrames(world)
    assert set(frames.names) == set(world.link_names.values())
    Q = np.random.default_rng(1).uniform(world.lower, world.upper, size=(3, world.dof))
    T = frames(Q)
    for q, Tq in zip(Q, T, strict=True):
        ref = world.link_poses(q)
        for name, Tl in zip(frames.names, Tq, strict=True):
            assert np.allclose(Tl, ref[name], atol=1e-6), name


@pytest.mark.parametrize("world_fixture", ["ur5_world", "sawyer_world"])
def test_link_geometry_matches_pybullet(world_fixture, request):
    """URDF primitives placed at the logged link frames sit where PyBullet puts its shapes."""
    world = request.getfixturevalue(world_fixture)
    c = world.client
    geom = link_geometry(world)
    by_name = {n: j for j, n in world.link_names.items()}
    q = np.random.default_rng(0).uniform(world.lower, world.upper)
    frames = LinkFrames(world)
    T = frames(q[None])
    world.set_q(q)
    for link, shapes in geom.items():
        j = by_name[link]
        if j == -1:
            pos, orn = c.getBasePositionAndOrientation(world.body)
        else:
            st = c.getLinkState(world.body, j, computeForwardKinematics=True)
            pos, orn = st[0], st[1]
        com = np.eye(4)
        com[:3, :3] = Rotation.from_quat(orn).as_matrix()
        com[:3, 3] = pos
        data = c.getCollisionShapeData(world.body, j)
        assert len(data) == len(shapes), link
        for shape, d in zip(shapes, data, strict=True):
            local = np.eye(4)
            local[:3, :3] = Rotation.from_quat(d[6]).as_matrix()
            local[:3, 3] = d[5]
            ours = T[0, frames.names.index(link)] @ shape.local
            theirs = com @ local
            assert np.allclose(ours, theirs, atol=1e-6), link


def test_capsules_start_at_their_lower_cap():
    """Rerun's capsule runs from its origin along +z; URDF's is centred on its origin."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("x", np.pi / 2).as_matrix()
    T[:3, 3] = (1.0, 2.0, 3.0)
    arch = shape_archetypes([Shape("capsule", (0.05, 0.2), T)])["capsule"]
    (start,) = arch.translations.as_arrow_array().to_pylist()
    assert np.allclose(start, np.array([1.0, 2.0, 3.0]) - 0.1 * T[:3, 2], atol=1e-6)
