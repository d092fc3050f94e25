"""`render_mode="human"` for the bookshelf envs: a wrapper that streams every reset and step to a
live Rerun viewer, as Gymnasium's `HumanRendering` shows an `rgb_array` env in a window.

`gym.make(id, render_mode="human")` applies it (the registered entry point,
`hap_gym.make_bookshelf`, wraps the env); `viewer=` gives a recording stream of your own
(connected to a running viewer with `connect_grpc()`, or saving to a file), else a viewer is
spawned at the first reset. The env itself never imports viz: it only knows its render mode, and
`render()` returns None in "human", as Gymnasium specifies.
"""

from __future__ import annotations

import sys
import uuid
from pathlib import Path
from typing import Any

import gymnasium as gym
import rerun as rr

from hap_gym.viz.trace import EpisodeLogger


class LiveViewer(gym.Wrapper):
    """Streams every reset and step of a bookshelf env (made with `render_mode="human"`) to a
    Rerun viewer, under `/<env name>`, with the same entities as a trace."""

    def __init__(self, env: gym.Env, viewer: rr.RecordingStream | None = None) -> None:
        super().__init__(env)
        if env.render_mode != "human":
            raise ValueError("LiveViewer shows an env made with render_mode='human'")
        if viewer is not None and not isinstance(viewer, rr.RecordingStream):
            raise TypeError(f"viewer must be a rerun.RecordingStream, got {type(viewer).__name__}")
        self._viewer = viewer
        self._logger: EpisodeLogger | None = None  # made at the first reset

    @property
    def spec(self):
        """The env's spec: its `render_mode="human"` (and `viewer`) make the entry point apply
        this wrapper again, so the wrapper is not one of the spec's additional wrappers (whose
        copy would also have to copy the recording stream, which cannot be copied)."""
        return self.env.spec

    def _live(self) -> EpisodeLogger:
        if self._logger is None:
            rec = self._viewer
            if rec is None:
                rec = rr.RecordingStream(
                    application_id="hap-gym", recording_id=f"hap-gym-live-{uuid.uuid4()}"
                )
                exe = Path(sys.executable).with_name("rerun")
                try:
                    rr.spawn(executable_path=str(exe) if exe.exists() else None, recording=rec)
                except RuntimeError as e:
                    raise RuntimeError(
                        "render_mode='human' streams to a Rerun viewer and could not start one "
                        f"({e.__class__.__name__}: {str(e).splitlines()[0]}); install the viewer "
                        "(pip install rerun-sdk), pass viewer=<a rerun RecordingStream>, or use "
                        "render_mode='rgb_array'"
                    ) from None
            u = self.env.unwrapped
            self._logger = EpisodeLogger(u, rec, root=u.view.spec.name)
        return self._logger

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._live().after_reset(obs, info)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._live().after_step(action, obs, float(reward), terminated, truncated, info)
        return obs, reward, terminated, truncated, info
