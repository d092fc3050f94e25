"""Long runs in short: the world's PyBullet scene rebuild (which frees the shapes PyBullet keeps
after `removeBody`) changes no answer, and a short soak of random valid actions
(`hap_gym.bench.bench_soak`) neither crashes, leaves tasks pending, keeps bodies, nor grows in
memory per episode."""

from __future__ import annotations

import numpy as np
import pytest

import hap_gym.scene.world as world_mod
from hap_gym.bench import bench_soak, theil_sen_slope
from hap_gym.config.spec import load_env_spec
from hap_gym.scene.layout import has_pedestal
from hap_gym.scene.taskspace import sample_objects
from hap_gym.scene.world import World

#: the short soak: 1-task episodes (a reset and 2-3 steps each), about 50 per second
SOAK_ENV, SOAK_EPISODES, SOAK_TASKS = "bookshelf-ur5", 100, 1
#: KB of C heap in use per episode (`heap_growth_kb_per_episode`: glibc's count of bytes
#: allocated and not freed, which memory freed by earlier tests cannot hide, as it hides an RSS
#: rise). The leak this catches, PyBullet keeping every removed object's collision and visual
#: shapes (about 5 KB per object, 2-5 objects per reset), read 16.0-16.8 KB/episode in this
#: soak before the fix; the fixed code reads -0.6 to 0.7. 4 KB would catch a leak of a single
#: object per reset.
GROWTH_BOUND_KB = 4.0


def _answers(w: World, Q: np.ndarray) -> tuple:
    """What the PyBullet side of the world answers: validity, distance rows, a picture."""
    idx, d, grad = w.distance_terms_bullet(Q[:20], 0.05)
    w.set_q(Q[0])
    return (
        w.are_valid_bullet(Q),
        w.are_valid(Q),
        idx,
        d,
        grad,
        w.camera_image(160, 120),
        (w.body, *w.obstacle_bodies),
        w.client.getNumBodies(),
    )


def test_scene_rebuild_changes_no_answer(monkeypatch):
    """With a budget that forces a rebuild at the next `set_objects`, the rebuilt scene (robot,
    shelf, pedestal, filters, base pose) answers every PyBullet query bit for bit as before,
    with the same body ids, on the mobile env (pedestal, three bases) away from its home base."""
    spec = load_env_spec("bookshelf-ur5-mobile")
    rng = np.random.default_rng(3)
    objects = sample_objects(spec, rng)
    with World(spec) as w:
        Q = rng.uniform(w.lower, w.upper, size=(400, w.dof))
        Q[:50] = w.home_solutions[0] + rng.normal(0, 0.3, size=(50, w.dof))  # near the shelf
        monkeypatch.setattr(world_mod, "OBJECT_SHAPE_BUDGET", len(objects))
        w.set_objects(objects)
        w.set_base(2)
        before = _answers(w, Q)
        w.are_valid_bullet(Q[-1:])  # leaves the joints there
        still = w.camera_image(160, 120)
        assert w.rebuilds == 0
        w.set_objects(objects)  # over the budget: rebuilt first
        assert w.rebuilds == 1
        assert np.array_equal(w.camera_image(160, 120), still)  # the joint state is kept
        after = _answers(w, Q)
    assert 0 < before[0].sum() < len(Q)  # some configurations collide, some do not
    for a, b in zip(before, after, strict=True):
        assert np.array_equal(a, b)


def test_theil_sen_ignores_a_burst_least_squares_does_not():
    x = np.arange(100.0)
    y = 0.5 * x
    y[60:] += 400.0  # one burst
    assert theil_sen_slope(x, y) == 0.5
    assert np.polyfit(x, y, 1)[0] > 5.0


def test_short_soak_holds():
    """No crash, no pending task at a terminated episode's end, no lost task, no body left
    behind, and C heap growth per episode under `GROWTH_BOUND_KB` (the old leak read 4x it)."""
    r = bench_soak(SOAK_ENV, episodes=SOAK_EPISODES, tasks=SOAK_TASKS, seed=0)
    if r["heap_growth_kb_per_episode"] is None:
        pytest.skip("no glibc mallinfo2 here: the C heap in use cannot be read")
    assert r["crashes"] == 0, r["first_error"]
    assert r["episodes_terminated_with_pending"] == 0 and r["tasks_lost"] == 0
    # only a truncated episode may end with a task pending (1 of these: home from home 8 times)
    assert r["pending_tasks_at_end"] <= r["episodes_truncated_with_pending"] * SOAK_TASKS
    spec = load_env_spec(SOAK_ENV)  # the robot, the shelf, the pedestal, the objects
    assert r["bodies_max"] <= 2 + has_pedestal(spec.base) + spec.objects.count[1]
    assert r["heap_growth_kb_per_episode"] < GROWTH_BOUND_KB, r
