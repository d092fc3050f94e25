"""The bookshelf env's action codec: its spaces, masks and parsing, and what every agent and
learner shares about actions (seed waypoints, the learner's flat masks, flat spaces).

An action is `Dict(task, candidate, seed, seed_length)`: `task = max_tasks` means "go home",
`candidate` picks one of the task's candidate slots, `seed[:seed_length]` are interior waypoints
for the motion pipeline (0: a straight line). The masks forbid exactly the invalid choices: done,
failed or padding tasks, unreachable tasks, and candidates at another base pose than the current
one away from home (the mobile base moves only at home). Home is always valid.

Two kinds of wrong action: a *malformed* one (not a dict, missing or unknown keys, a field that
is not an integer scalar, a seed of the wrong shape or with non-finite waypoints, a seed length
without a seed) is a plain `ValueError` whatever the env's policy; an *invalid choice* (a `task`,
`candidate` or `seed_length` that is out of its range or that the masks forbid) is an
`InvalidChoice`, which the env's `invalid_action` policy handles (`bookshelf.BookshelfEnv`).

Vector envs: a Gymnasium vector env's parent batches the action space (`batch_space`) and splits
the batched action into per-env actions (`iterate`) without seeing the workers' masks. Both are
Gymnasium's `singledispatch` extension points, registered here for this module's spaces: the
batched space is a `BatchedActions` (`BatchedIndices` for `DiscreteActions`), and `iterate`
hands each sub-env a `VectorAction` (a dict; `VectorIndex`, an int), so the env knows an action
came from a vector env's batch, whatever the vector env and however it was made.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space, iterate

from hap_gym.sequencing.problem import PENDING

STATUS_NAMES = ("padding", "pending", "done", "failed")


class InvalidChoice(ValueError):
    """A well-formed action whose `task`, `candidate` or `seed_length` is out of range or masked:
    what the env's `invalid_action` policy handles (a malformed action is a plain ValueError)."""


class MaskedDict(spaces.Dict):
    """The action space. It holds no reference to the env, so it pickles (vector envs send it
    between processes); the env gives it a copy of its `action_masks()` after every reset and
    step, and `sample()` draws a valid action from that copy. `sample(mask=env.action_masks())`
    draws from the given masks instead (e.g. from a vector env's `call("action_masks")`, whose
    batched space does not know them). Before the first reset `sample()` draws from the whole
    space, as `spaces.Dict` does."""

    def __init__(self, subspaces: dict[str, spaces.Space], seed=None) -> None:
        super().__init__(subspaces, seed=seed)
        self._masks: dict[str, np.ndarray] | None = None

    @property
    def masks(self) -> dict[str, np.ndarray] | None:
        """The copy of the env's masks that `sample()` draws from (None before a reset)."""
        return self._masks

    def set_masks(self, masks: dict[str, np.ndarray]) -> None:
        """The env's current `action_masks()` (copied), which `sample()` draws from."""
        self._masks = {k: np.array(v, dtype=bool) for k, v in masks.items()}

    def sample(self, mask: Any = None, probability: Any = None) -> dict[str, Any]:
        if probability is not None or (mask is not None and np.ndim(mask.get("candidate")) != 2):
            return super().sample(mask=mask, probability=probability)  # Gymnasium's per-key form
        masks = mask if mask is not None else self._masks
        if masks is None:
            return super().sample()
        rng = self.np_random
        task, candidate = valid_choice(masks, rng)
        W = self["seed_length"].n - 1
        return {
            "task": task,
            "candidate": candidate,
            "seed": self["seed"].sample(),
            "seed_length": int(rng.integers(0, W + 1)),
        }


def valid_choice(masks: dict[str, np.ndarray], rng: np.random.Generator) -> tuple[int, int]:
    """A `(task, candidate)` drawn uniformly among the valid tasks (home included), then among
    the task's valid candidates (any slot for home, which ignores it)."""
    task = int(rng.choice(np.flatnonzero(masks["task"])))
    cand = masks["candidate"]
    row = cand[task] if task < len(cand) else np.ones(cand.shape[1], dtype=bool)
    return task, int(rng.choice(np.flatnonzero(row)))


class VectorAction(dict):
    """One sub-env's action, split from a Gymnasium vector env's batched action (what `iterate`
    of a `BatchedActions` yields): the env takes it like any dict, and knows from its type that
    it was chosen where the env's masks were not known (the `"auto"` policy reads that)."""


class VectorIndex(int):
    """One sub-env's flat action split from a Gymnasium vector env's batch of `DiscreteActions`
    envs (`iterate` of a `BatchedIndices`); `DiscreteActions` passes the mark on."""


class BatchedActions(spaces.Dict):
    """A Gymnasium vector env's batched `MaskedDict`: Gymnasium's batched Dict (its `sample()`
    draws uniformly, as the parent does not see the workers' masks), whose `iterate` marks each
    sub-env's action as a `VectorAction`. `sample(mask=envs.call("action_masks"))` (one mask
    dict per sub-env) draws a valid action for every sub-env instead."""

    def sample(self, mask: Any = None, probability: Any = None) -> dict[str, Any]:
        if probability is not None or mask is None or isinstance(mask, dict):
            return super().sample(mask=mask, probability=probability)
        rng = self.np_random
        W = int(self["seed_length"].nvec[0]) - 1
        choices = [valid_choice(m, rng) for m in mask]
        return {
            "task": np.array([t for t, _ in choices], dtype=self["task"].dtype),
            "candidate": np.array([c for _, c in choices], dtype=self["candidate"].dtype),
            "seed": self["seed"].sample(),
            "seed_length": rng.integers(0, W + 1, len(choices)).astype(self["seed_length"].dtype),
        }


@batch_space.register(MaskedDict)
def _batch_masked_dict(space: MaskedDict, n: int = 1) -> BatchedActions:
    plain = batch_space.dispatch(spaces.Dict)(space, n)
    return BatchedActions(plain.spaces, seed=plain.np_random)


@iterate.register(BatchedActions)
def _iterate_batched_actions(space: BatchedActions, items: Any):
    for item in iterate.dispatch(spaces.Dict)(space, items):
        yield VectorAction(item)


def action_space(
    max_tasks: int, max_candidates: int, max_seed_waypoints: int, lower, upper
) -> MaskedDict:
    """The action space of an env of these sizes and joint limits."""
    lo, hi, W = np.asarray(lower), np.asarray(upper), int(max_seed_waypoints)
    return MaskedDict(
        {
            "task": spaces.Discrete(max_tasks + 1),
            "candidate": spaces.Discrete(max_candidates),
            "seed": spaces.Box(np.tile(lo, (W, 1)), np.tile(hi, (W, 1)), dtype=np.float64),
            "seed_length": spaces.Discrete(W + 1),
        },
    )


def action_masks(
    status: np.ndarray, slot_count: np.ndarray, slot_base: np.ndarray, base: int, at_home: bool
) -> dict[str, np.ndarray]:
    """Valid choices: `task` (T + 1,), last = home (always valid), and `candidate` (T, C), from
    the task status (T,), the distinct candidates per task (T,), each slot's base pose (T, C),
    the current base and whether the robot is at home."""
    T, C = slot_base.shape
    task = np.zeros(T + 1, dtype=bool)
    cand = np.zeros((T, C), dtype=bool)
    open_ = (status == PENDING) & (slot_count > 0)
    if at_home:
        cand[open_] = True
    else:
        cand[open_] = slot_base[open_] == base
    task[:T] = cand.any(axis=1)
    task[T] = True
    return {"task": task, "candidate": cand}


@dataclass(frozen=True)
class Move:
    """A parsed action: the task (-1: home), its goal configuration and base pose, and the seed's
    interior waypoints (None: none given)."""

    task: int
    goal: np.ndarray
    base: int
    seed: np.ndarray | None


def parse_action(
    action: Any,
    masks: dict[str, np.ndarray],
    status: np.ndarray,
    slots: np.ndarray,
    slot_base: np.ndarray,
    base: int,
    q_home: np.ndarray,
    max_seed_waypoints: int,
) -> Move:
    """Validate an action against the masks (nothing changes in the env when it raises). Its
    form first: a malformed action is a `ValueError` naming the field and what is wrong. Then
    its choices: an out-of-range or masked `task`, `seed_length` or `candidate` (home ignores
    the candidate) is an `InvalidChoice`, a `ValueError` that names the field too."""
    T, C, dof = slots.shape
    keys = ("task", "candidate", "seed", "seed_length")
    if not isinstance(action, dict):
        raise ValueError(f"action must be a dict with keys {sorted(keys)}")
    missing = {"task"} - set(action)
    extra = set(action) - set(keys)
    if missing or extra:
        raise ValueError(f"action: missing keys {sorted(missing)}, unknown keys {sorted(extra)}")
    task = as_int(action["task"], "action['task']")
    L = as_int(action.get("seed_length", 0), "action['seed_length']")
    c = as_int(action.get("candidate", 0), "action['candidate']")
    W = int(max_seed_waypoints)
    seed = None
    if L > 0:
        if "seed" not in action:
            raise ValueError("action['seed_length'] > 0 but no action['seed']")
        S = np.asarray(action["seed"], dtype=float)
        if S.shape != (W, dof):
            raise ValueError(f"action['seed'] must have shape ({W}, {dof}), got {S.shape}")
        if not np.isfinite(S[:L]).all():
            raise ValueError("action['seed'] has non-finite waypoints")
        seed = S[:L]
    # the form is right: what is left is the choice
    if not 0 <= task <= T:
        raise InvalidChoice(f"action['task'] = {task} out of range 0..{T}")
    if not masks["task"][task]:
        raise InvalidChoice(
            f"action['task'] = {task} is masked: task is {STATUS_NAMES[status[task]]}"
        )
    if not 0 <= L <= W:
        raise InvalidChoice(f"action['seed_length'] = {L} out of range 0..{W}")
    if task == T:
        return Move(-1, np.asarray(q_home, dtype=float).copy(), int(base), seed)
    if not 0 <= c < C:
        raise InvalidChoice(f"action['candidate'] = {c} out of range 0..{C - 1}")
    if not masks["candidate"][task, c]:
        raise InvalidChoice(
            f"action['candidate'] = {c} of task {task} is masked: its base pose "
            f"{int(slot_base[task, c])} differs from the current one ({base}) and the "
            "robot is not at home"
        )
    return Move(task, slots[task, c].copy(), int(slot_base[task, c]), seed)


def as_int(v: Any, name: str) -> int:
    """`v` as a Python int; a `ValueError` naming `name` if it is not an integer scalar."""
    a = np.asarray(v)
    if a.shape != () or not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"{name} must be an integer, got {v!r}")
    return int(a)


def seed_waypoints(path: np.ndarray | None, W: int, dof: int, fill: np.ndarray) -> dict:
    """The env's `seed`/`seed_length` action fields for a full seed path (interior waypoints,
    subsampled to at most W)."""
    out = np.broadcast_to(np.asarray(fill, dtype=float), (W, dof)).copy()
    if path is None or len(path) <= 2:
        return {"seed": out, "seed_length": 0}
    inner = path[1:-1]
    if len(inner) > W:
        inner = inner[np.round(np.linspace(0, len(inner) - 1, W)).astype(int)]
    out[: len(inner)] = inner
    return {"seed": out, "seed_length": len(inner)}


def learner_masks(candidate_mask: np.ndarray, at_home: np.ndarray) -> np.ndarray:
    """Flat masks `(..., T·C + 1)` from candidate masks `(..., T·C)` and at-home flags `(...)`:
    the candidates, then home, except home from home while a task can be chosen (a zero-cost
    no-op the env allows; a learner would idle on it to truncation)."""
    cand = np.asarray(candidate_mask) > 0
    home = ~((np.asarray(at_home) > 0) & cand.any(axis=-1))
    return np.concatenate([cand, home[..., None]], axis=-1)


class MaskedDiscrete(spaces.Discrete):
    """The flat action space (`DiscreteActions`). `sample()` without a mask draws among the valid
    actions of the env's `MaskedDict` action space's copy of the masks (a space, not the env: it
    pickles); `sample(mask=wrapper.action_masks().astype(np.int8))` draws from the given mask."""

    def __init__(self, n: int, source: MaskedDict | None = None) -> None:
        super().__init__(n)
        self.source = source

    def sample(self, mask: Any = None, probability: Any = None) -> np.int64:
        if mask is None and probability is None and self.source is not None:
            m = self.source.masks
            if m is not None:
                mask = np.concatenate([m["candidate"].reshape(-1), [True]]).astype(np.int8)
        return super().sample(mask=mask, probability=probability)


class BatchedIndices(spaces.MultiDiscrete):
    """A Gymnasium vector env's batched `MaskedDiscrete` (`DiscreteActions`): Gymnasium's
    MultiDiscrete, whose `iterate` marks each sub-env's index as a `VectorIndex`."""


@batch_space.register(MaskedDiscrete)
def _batch_masked_discrete(space: MaskedDiscrete, n: int = 1) -> BatchedIndices:
    plain = batch_space.dispatch(spaces.Discrete)(space, n)
    return BatchedIndices(plain.nvec, dtype=plain.dtype, seed=plain.np_random, start=plain.start)


@iterate.register(BatchedIndices)
def _iterate_batched_indices(space: BatchedIndices, items: Any):
    for item in iterate.dispatch(spaces.MultiDiscrete)(space, items):
        yield VectorIndex(item)


def flat_space(sp: spaces.Space) -> spaces.Space:
    """The same space with every array flattened to 1-D (what SB3's MultiInputPolicy expects)."""
    if isinstance(sp, spaces.Box):
        return spaces.Box(sp.low.reshape(-1), sp.high.reshape(-1), dtype=sp.dtype)
    if isinstance(sp, spaces.MultiDiscrete):
        return spaces.MultiDiscrete(sp.nvec.reshape(-1))
    if isinstance(sp, spaces.MultiBinary):
        return spaces.MultiBinary(int(np.prod(sp.shape)))
    return sp
