"""Rerun traces: a comparison `.rrd` read back with Rerun's own loader, the blueprint, the robot
geometry, and the headless screenshot."""

from __future__ import annotations

from collections import defaultdict

import gymnasium as gym
import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader
from scipy.spatial.transform import Rotation

import hap_gym  # noqa: F401  (registers the envs)
from hap_gym.agents import make as make_agent
from hap_gym.rollout import record_comparison
from hap_gym.sequencing.problem import DONE, FAILED, PENDING
from hap_gym.viz.blueprint import PLOTS, SUMMARY_ENTITY, summary_markdown
from hap_gym.viz.robot import (
    LinkFrames,
    Shape,
    link_geometry,
    shape_archetypes,
    tool_link,
)
from hap_gym.viz.screenshot import screenshot, screenshot_at
from hap_gym.viz.segments import densify, failure_cause, step_event
from hap_gym.viz.style import (
    CURRENT,
    STATUS_CLASSES,
    TOOL_COLOR,
    subspace_class,
    subspace_labels,
)
from hap_gym.viz.trace import FAILURE_HOLD_S, STEP_METRICS, TraceWrapper, episode_timeline

AGENTS = ["hap", "greedy"]
EPISODES, TASKS, SEED = 2, 6, 0


@pytest.fixture(scope="module")
def env():
    e = gym.make("hap_gym/Bookshelf-UR5-v0", num_tasks=TASKS, motion="fast")
    yield e
    e.close()


@pytest.fixture(scope="module")
def trace(env, tmp_path_factory):
    path = tmp_path_factory.mktemp("trace") / "cmp.rrd"
    records = record_comparison(env, AGENTS, episodes=EPISODES, tasks=TASKS, seed=SEED, path=path)
    return path, _as_rows(records)


def _as_rows(records):
    """Each agent's episode records as their rows, with the agent's subspaces of the tasks."""
    return {
        a: [{**r.row(), "task_subspaces": r.task_subspaces.tolist()} for r in recs]
        for a, recs in records.items()
    }


MONO = ("TextLog:text", "TextLog:level", "TextDocument:text", "Clear:is_recursive")


def _rows(path):
    """entity path -> list of rows (static, {timeline: value}, {column: value}); rows of one
    entity in logging order (row ids grow), mono components unwrapped."""
    out: dict = defaultdict(list)
    for ch in RrdReader(path).store().stream():
        batch = ch.to_record_batch()
        cols = {n: batch.column(n).to_pylist() for n in batch.schema.names}
        for r in range(batch.num_rows):
            times = {t: cols[t][r] for t in ch.timeline_names if cols[t][r] is not None}
            data = {n: v[r] for n, v in cols.items() if ":" in n and v[r] is not None}
            for n in MONO:
                if n in data:
                    (data[n],) = data[n]
            out[ch.entity_path].append((cols["rerun.controls.RowId"][r], ch.is_static, times, data))
    return {e: [row[1:] for row in sorted(rs, key=lambda row: row[0])] for e, rs in out.items()}


def _on(rows, timeline):
    """The rows logged on `timeline`, in its order (ties in logging order)."""
    return sorted((r for r in rows if timeline in r[1]), key=lambda r: r[1][timeline])


def _context(data):
    """class id -> label of a logged AnnotationContext row."""
    entries = data["AnnotationContext:context"]
    entries = entries[0] if entries and isinstance(entries[0], list) else entries
    return {c["class_id"]: c["class_description"]["info"]["label"] for c in entries}


def _seconds(t):
    return t.total_seconds() if hasattr(t, "total_seconds") else t * 1e-9


@pytest.fixture(scope="module")
def rows(trace):
    return _rows(trace[0])


def test_comparison_results(trace):
    _, results = trace
    assert set(results) == set(AGENTS)
    for name in AGENTS:
        assert len(results[name]) == EPISODES
        for e, ep in enumerate(results[name]):
            assert ep["seed"] == SEED + e and ep["tasks"] == TASKS
            assert ep["steps"] == ep["segments"] >= 1
            assert {"planning_success_rate", "exec_time_per_task_s", "max_jerk"} <= set(ep)
    # the failure tests below need failures to look at: this seed has some (fast motion)
    assert sum(ep["failed_segments"] for eps in results.values() for ep in eps) > 0


def test_trace_entities(trace, rows, env):
    _, results = trace
    view = env.unwrapped.view
    links = set(link_geometry(view.robot, view.link_names))
    assert {"base_link", "shoulder_link", "tool0"} <= links
    for name in AGENTS:
        r = f"/{name}"
        expected = {
            f"{r}/shelf",
            f"{r}/objects/boxes",
            f"{r}/objects/cylinders",
            f"{r}/tasks/status",
            f"{r}/tasks/subspace",
            f"{r}/tasks/labels",
            f"{r}/legend/status",
            f"{r}/legend/subspace",
            f"{r}/legend/labels",
            f"{r}/segments/0/seed",
            f"{r}/episode/sequencing_time_s",
            f"{r}/events",
            *(f"{r}/robot/{link}" for link in links),
            *(f"{r}/metrics/{m}" for m in STEP_METRICS),
        }
        missing = expected - set(rows)
        assert not missing, f"missing entities: {sorted(missing)}"
        assert all(static for static, _, _ in rows[f"{r}/shelf"])
        for e, ep in enumerate(results[name]):
            tl = episode_timeline(e)
            n = ep["steps"]
            seeds = [i for i in range(n + 1) if _on(rows.get(f"{r}/segments/{i}/seed", []), tl)]
            assert seeds == list(range(n))
            paths = [i for i in range(n + 1) if _on(rows.get(f"{r}/segments/{i}/path", []), tl)]
            assert len(paths) == ep["segments"] - ep["failed_segments"]


def test_task_status_classes(trace, rows):
    """Per agent and episode, the status dots carry the annotation classes; the episode ends
    with as many `done` dots as the env reports done tasks, and each step first highlights
    its target as `current`."""
    _, results = trace
    for name in AGENTS:
        (ctx,) = [d for s, _, d in rows[f"/{name}/tasks/status"] if s]
        classes = _context(ctx)
        assert classes == {k: v[0] for k, v in STATUS_CLASSES.items()}
        for e, ep in enumerate(results[name]):
            status = [
                d["Points3D:class_ids"]
                for _, _, d in _on(rows[f"/{name}/tasks/status"], episode_timeline(e))
            ]
            assert status[0] == [PENDING] * TASKS  # the reset
            final = status[-1]
            assert final.count(DONE) == ep["tasks_done"]
            assert final.count(FAILED) == ep["tasks_failed"]
            assert CURRENT not in final
            assert sum(CURRENT in s for s in status) == ep["task_segments"]
        (sub_ctx,) = [d for s, _, d in rows[f"/{name}/tasks/subspace"] if s]
        labels = _context(sub_ctx)
        assert labels[0] == "no subspace" and labels[1].startswith("S0 (")


def test_rings_show_the_acting_agents_subspaces(trace, rows):
    """At each episode's start the last rings logged are the subspaces the agent's own plan
    gives the tasks: HAP's match for HAP, none for greedy (it has no subspaces)."""
    _, results = trace
    for name in AGENTS:
        for e, ep in enumerate(results[name]):
            at_start = [
                d["LineStrips3D:class_ids"]
                for _, t, d in _on(rows[f"/{name}/tasks/subspace"], episode_timeline(e))
                if _seconds(t[episode_timeline(e)]) == 0.0
            ]
            assert at_start[-1] == [subspace_class(k) for k in ep["task_subspaces"]]
            if name == "greedy":
                assert set(ep["task_subspaces"]) == {-1}
    assert any(k >= 0 for ep in results["hap"] for k in ep["task_subspaces"])


def test_recorded_subspaces_are_haps_own_match(trace, env):
    """The subspaces a comparison records for HAP are what a fresh HAP agent reports for the
    same episode (an independent run: same seed and task count), task by task."""
    _, results = trace
    for e, ep in enumerate(results["hap"]):
        obs, info = env.reset(seed=SEED + e, options={"num_tasks": TASKS})
        agent = make_agent("hap", env)
        agent.reset(obs, info)
        assert ep["task_subspaces"] == agent.task_subspaces().tolist()


def test_episodes_are_separate(trace, rows):
    """Each episode has its own timeline starting at 0, and on the all-episode timelines each
    of the previous episode's segment entities is cleared at the next reset."""
    _, results = trace
    reset1 = max(results[a][0]["steps"] for a in AGENTS) + 1  # the aligned reset of episode 1
    for name in AGENTS:
        n0 = results[name][0]["steps"]
        for i in range(n0):
            for part in ("seed", "path", "failure"):
                logged = rows.get(f"/{name}/segments/{i}/{part}", [])
                if not _on(logged, episode_timeline(0)):
                    continue
                clears = [t for _, t, d in logged if "Clear:is_recursive" in d]
                assert [t["step"] for t in clears] == [reset1], (name, i, part)
                assert not any(episode_timeline(1) in t for t in clears)
        for e, ep in enumerate(results[name]):
            tl = episode_timeline(e)
            tool = [_seconds(t[tl]) for _, t, _ in _on(rows[f"/{name}/robot/tool0"], tl)]
            assert tool[0] == 0.0
            hold = FAILURE_HOLD_S * ep["failed_segments"]
            assert max(tool) <= ep["exec_time_s"] + hold + 1e-6
            reward = [_seconds(t[tl]) for _, t, _ in _on(rows[f"/{name}/metrics/reward"], tl)]
            assert len(reward) == ep["steps"]  # plots restart: only this episode's steps
            assert reward[-1] == pytest.approx(ep["exec_time_s"] + hold, abs=1e-6)


def test_failure_markers(trace, rows):
    """Every failed segment has a red failure marker named with its cause and a WARN event."""
    _, results = trace
    for name in AGENTS:
        for e, ep in enumerate(results[name]):
            tl = episode_timeline(e)
            markers = [
                d["Points3D:labels"][0]
                for i in range(ep["steps"])
                for _, _, d in _on(rows.get(f"/{name}/segments/{i}/failure", []), tl)
                if "Points3D:labels" in d
            ]
            assert len(markers) == ep["failed_segments"]
            hidden = [  # after the hold the marker stays, its label hidden
                _seconds(t[tl])
                for i in range(ep["steps"])
                for _, t, d in _on(rows.get(f"/{name}/segments/{i}/cause", []), tl)
                if d.get("Points3D:show_labels") in ([False], False)
            ]
            assert len(hidden) == ep["failed_segments"]
            assert all(" failed: " in m and not m.endswith(": ") for m in markers)
            warns = [
                d["TextLog:text"]
                for _, _, d in _on(rows[f"/{name}/events"], tl)
                if d["TextLog:level"] == "WARN"
            ]
            assert len(warns) == ep["failed_segments"]
            assert all("FAILED: " in w for w in warns)


def test_text_log(trace, rows):
    """Per agent and episode: a start line, one line per step naming the `step` timeline's
    value, and an end line."""
    _, results = trace
    for name in AGENTS:
        for e, ep in enumerate(results[name]):
            ev = _on(rows[f"/{name}/events"], episode_timeline(e))
            texts = [d["TextLog:text"] for _, _, d in ev]
            assert len(texts) == ep["steps"] + 2
            assert texts[0].startswith(f"{name}: episode {e} start")
            assert f"{ep['tasks_done']}/{ep['tasks']} tasks done" in texts[-1]
            for (_, t, _), text in zip(ev[1:-1], texts[1:-1], strict=True):
                assert text.startswith(f"{name}: step {t['step']} (episode {e}, ")


def test_summary_document(trace, rows):
    _, results = trace
    docs = rows[f"/{SUMMARY_ENTITY}"]
    assert len(docs) == EPISODES and all(static for static, _, _ in docs)  # one per episode
    static, _, d = docs[-1]  # the last static write is what the viewer shows
    assert d["TextDocument:text"] == summary_markdown(results)
    for name in AGENTS:
        for e in range(EPISODES):
            assert f"| {name} | {e} |" in d["TextDocument:text"]


def _blueprint_views(path):
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1
    (bp,) = reader.blueprints()
    views: dict[str, dict[str, list]] = defaultdict(dict)
    for ch in reader.store(store=bp).stream():
        batch = ch.to_record_batch()
        view = ch.entity_path.split("/")[2] if ch.entity_path.startswith("/view/") else None
        for col in batch.schema.names:
            if ":" in col and view is not None:
                value = batch.column(col).to_pylist()[-1]
                one = col.split(":", 1)[1] != "query" and isinstance(value, list)
                views[view][col.split(":", 1)[1]] = value[0] if one and len(value) == 1 else value
    return views


def test_blueprint(trace):
    """3D views per agent with an explicit eye, plots overlaying the agents, the text log and
    the summary view; side panels collapsed."""
    path, _ = trace
    views = _blueprint_views(path)
    kind = {v: d["class_identifier"] for v, d in views.items() if "class_identifier" in d}
    spatial = {views[v]["space_origin"] for v, k in kind.items() if k == "3D"}
    assert spatial == {f"/{a}" for a in AGENTS}
    eyes = [d for d in views.values() if "position" in d and "look_target" in d]
    assert len(eyes) == len(AGENTS)
    series = {
        views[v]["display_name"]: set(views[v]["query"])
        for v, k in kind.items()
        if k == "TimeSeries"
    }
    assert set(series) == {title for _, title in PLOTS}
    for m, title in PLOTS:
        assert {f"+ /{a}/metrics/{m}" for a in AGENTS} <= series[title]
    (log,) = [v for v, k in kind.items() if k == "TextLog"]
    assert set(views[log]["query"]) == {f"+ /{a}/events" for a in AGENTS}
    (doc,) = [v for v, k in kind.items() if k == "TextDocument"]
    assert views[doc]["space_origin"] == f"/{SUMMARY_ENTITY}"
    (legend,) = [v for v, k in kind.items() if k == "2D"]
    assert views[legend]["space_origin"] == f"/{AGENTS[0]}/legend"
    reader = RrdReader(path)
    (bp,) = reader.blueprints()
    states = {
        ch.entity_path: ch.to_record_batch().column("PanelBlueprint:state").to_pylist()[-1]
        for ch in reader.store(store=bp).stream()
        if "PanelBlueprint:state" in ch.to_record_batch().schema.names
    }
    assert states["/blueprint_panel"] == states["/selection_panel"] == [2], states


def test_episodes_start_together(env, tmp_path):
    """Over several episodes every agent's reset is logged at the same step and traj_time."""
    path = tmp_path / "two.rrd"
    results = _as_rows(record_comparison(env, AGENTS, episodes=2, tasks=2, seed=5, path=path))
    rows = _rows(path)
    first = [results[a][0] for a in AGENTS]
    s0 = max(ep["steps"] for ep in first) + 1
    t0 = max(ep["exec_time_s"] + FAILURE_HOLD_S * ep["failed_segments"] for ep in first)
    for name in AGENTS:
        resets = sorted(  # the rings at the reset, and again once the agent has planned
            {
                (t["step"], _seconds(t["traj_time"]))
                for static, t, d in rows[f"/{name}/tasks/subspace"]
                if not static
            }
        )
        assert [s for s, _ in resets] == [0, s0]
        assert resets[1][1] == pytest.approx(t0, abs=1e-6)


class _Tap(gym.Wrapper):
    """Records the actions it is given and what the env returns (under the wrapper tested)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.actions: list = []
        self.returned: list = []

    def reset(self, **kwargs):
        out = self.env.reset(**kwargs)
        self.returned.append(out)
        return out

    def step(self, action):
        self.actions.append(action)
        out = self.env.step(action)
        self.returned.append(out)
        return out


#: info fields that read the wall clock (they differ between two runs of one episode)
WALL_CLOCK = {"planning_time_s", "optimizer_time_s", "fallback_time_s", "ik_time_s"}


def _without_wall_clock(info: dict) -> dict:
    out = {k: v for k, v in info.items() if k not in WALL_CLOCK | {"motion_planning_time_s"}}
    for k in ("segment", "metrics"):
        if k in out:
            out[k] = _without_wall_clock(out[k])
    return out


def test_wrapper_is_transparent(env, tmp_path):
    """The trace wrapper hands the env the agent's actions and the agent the env's returns,
    value for value (a tap under the wrapper records both), and changes nothing in the episode:
    run again without the wrapper, the same seed gives the same observations, rewards and infos
    (wall-clock fields aside)."""
    rec = rr.RecordingStream(application_id="hap-gym-test", recording_id="transparent")
    rec.save(tmp_path / "one.rrd")
    tap = _Tap(env)
    w = TraceWrapper(tap, rec, root="solo", samples_per_segment=5)
    traced, actions = [w.reset(seed=3)], []
    agent = make_agent("greedy", w)
    agent.reset(*traced[0])
    n_q = []
    while True:
        obs, info = traced[-1][0], traced[-1][-1]
        actions.append(agent.act(obs, info))
        traced.append(w.step(actions[-1]))
        traj = env.unwrapped.last_trajectory
        n_q.append(len(traj["Q"]) if traced[-1][-1]["segment"]["success"] else 0)
        if traced[-1][2] or traced[-1][3]:
            break
    assert w.steps_logged == w.step_index == len(actions) >= 2
    np.testing.assert_equal(tap.actions, actions)
    np.testing.assert_equal(traced, tap.returned)  # obs arrays, rewards, flags, infos: all of it
    rec.flush()
    rec.disconnect()
    # the same episode directly on the env
    direct = [env.reset(seed=3)]
    for a in actions:
        direct.append(env.step(a))
    assert len(direct) == len(traced)
    for mine, theirs in zip(traced, direct, strict=True):
        np.testing.assert_equal(mine[:-1], theirs[:-1])
        np.testing.assert_equal(_without_wall_clock(mine[-1]), _without_wall_clock(theirs[-1]))
    rows = _rows(tmp_path / "one.rrd")
    steps = [t["step"] for static, t, _ in rows["/solo/robot/tool0"] if not static]
    # subsampled to samples_per_segment; a failed segment has no motion to log
    for i, n in enumerate(n_q, start=1):
        assert steps.count(i) == min(5, n), i


def test_summary_markdown_and_labels():
    m = {
        "tasks": 3,
        "tasks_done": 2,
        "motion_planning_time_s": 0.5,
        "exec_time_per_task_s": 1.25,
        "max_jerk": [10.0, float("nan")],
        "failed_segments": 1,
        "fallback_segments": 0,
    }
    table = summary_markdown({"hap": [m], "greedy": [{**m, "max_jerk": []}]})
    assert "| hap | 0 | 2/3 | 0.50 | 1.25 | 10 | 1 | 0 |" in table
    assert "| greedy | 0 | 2/3 | 0.50 | 1.25 | - | 1 | 0 |" in table
    assert subspace_labels([384, 25], [True, False]) == [
        "S0 (384 poses)",
        "S1 (25 poses, unreachable)",
    ]
    assert subspace_labels([5]) == ["S0 (5 poses)"]


def _links(world) -> list[str]:
    """The world's robot links in joint order (what `BookshelfEnv.view.link_names` holds)."""
    return [world.link_names[j] for j in sorted(world.link_names)]


@pytest.mark.parametrize(
    ("world_fixture", "tool"), [("ur5_world", "tool0"), ("sawyer_world", "tool")]
)
def test_tool_link_is_drawn(world_fixture, tool, request, tmp_path):
    """The link carrying the tool frame has collision shapes, drawn in the tool colour."""
    world = request.getfixturevalue(world_fixture)
    assert tool_link(world.robot.urdf, world.robot.tool_frame) == tool
    shapes = link_geometry(world.robot, _links(world))[tool]
    assert shapes
    arch = shape_archetypes(shapes, color=TOOL_COLOR)
    (kind,) = arch
    colors = arch[kind].colors.as_arrow_array().to_pylist()
    assert colors == [int.from_bytes(bytes((*TOOL_COLOR, 255)), "big")] * len(shapes)


@pytest.mark.parametrize("world_fixture", ["ur5_world", "sawyer_world"])
def test_link_frames_match_pybullet(world_fixture, request):
    world = request.getfixturevalue(world_fixture)
    frames = LinkFrames(world.robot, _links(world))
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
    geom = link_geometry(world.robot, _links(world))
    by_name = {n: j for j, n in world.link_names.items()}
    q = np.random.default_rng(0).uniform(world.lower, world.upper)
    frames = LinkFrames(world.robot, _links(world))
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


def test_unknown_shape_kind_is_an_error():
    with pytest.raises(ValueError, match="capsule"):
        shape_archetypes([Shape("capsule", (0.05, 0.2), np.eye(4))])


def test_screenshot_at_a_time(viewer_graphics, trace, tmp_path):
    """The headless viewer, driven through rerun.Viewer, renders the trace at a chosen time
    (skips, naming the Debian packages, where the viewer finds no graphics adapter)."""
    from PIL import Image

    out = screenshot_at(trace[0], tmp_path / "at.png", seconds=1.0, size="960x540")
    img = np.asarray(Image.open(out).convert("RGB"), dtype=float)
    assert img.shape[:2] == (540, 960)
    assert img.std() > 10


def test_screenshot(xvfb_graphics, trace, tmp_path):
    """The viewer renders the trace under Xvfb to a PNG with content (skips, naming the Debian
    packages, where Xvfb or a graphics adapter are absent)."""
    from PIL import Image

    out = screenshot(trace[0], tmp_path / "shot.png", size="960x540")
    img = np.asarray(Image.open(out).convert("RGB"), dtype=float)
    assert img.shape[0] >= 540 and img.shape[1] >= 960
    assert img.std() > 10  # not a blank frame


def test_segment_helpers():
    """The seed polyline keeps its waypoints; event text and cause follow the env's info."""
    w = np.array([[0.0, 0.0], [1.0, 2.0], [1.0, 0.0]])
    d = densify(w, per_edge=4)
    assert d.shape == (9, 2)
    assert np.allclose(d[[0, 4, 8]], w)
    seg = {
        "success": False,
        "planning_time_s": 2.5,
        "exec_time_s": 0.0,
        "fallback_used": True,
        "failure": "collision",
    }
    assert failure_cause(seg) == "collision"
    assert failure_cause({"failure": ""}) == "unknown cause"
    text, level = step_event("hap: step 3", seg)
    assert (text, level) == ("hap: step 3 FAILED: collision (planning 2500.0 ms)", "WARN")
    ok = {**seg, "success": True, "exec_time_s": 1.25, "failure": ""}
    assert step_event("h", ok) == ("h ok, exec 1.250 s, planning 2500.0 ms, fallback", "INFO")
