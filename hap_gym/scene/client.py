"""One owned PyBullet DIRECT connection.

pybullet_utils' `BulletClient` keeps its connection id in a private attribute, and the hot loops
(validity, closest points) call pybullet's functions directly with that id to skip its
per-call `functools.partial`. `PhysicsClient` owns the id itself and makes it public: `id`
for direct calls, and any pybullet function as a method with the id filled in.
"""

from __future__ import annotations

import functools
import inspect
import os
from typing import Any

from hap_gym.util.quiet import c_stdout_to_stderr

with c_stdout_to_stderr():
    import pybullet as p


class PhysicsClient:
    """A DIRECT connection: `client.loadURDF(...)` is `pybullet.loadURDF(...,
    physicsClientId=client.id)`. Closed by `close()` (or when collected, in the process that
    opened it)."""

    def __init__(self) -> None:
        with c_stdout_to_stderr():
            self._id = p.connect(p.DIRECT)
        if self._id < 0:
            raise RuntimeError("could not open a PyBullet DIRECT connection")
        self._pid = os.getpid()

    @property
    def id(self) -> int:
        """The physicsClientId to pass to pybullet's functions."""
        if self._id < 0:
            raise RuntimeError("this PyBullet connection is closed")
        return self._id

    @property
    def connected(self) -> bool:
        return self._id >= 0

    def close(self) -> None:
        """Disconnect (idempotent)."""
        if self._id >= 0:
            cid, self._id = self._id, -1
            if self._pid == os.getpid():
                try:
                    p.disconnect(physicsClientId=cid)
                except p.error:
                    pass

    def __del__(self) -> None:
        self.close()

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_") or name in ("connect", "disconnect"):
            raise AttributeError(
                f"PhysicsClient has no {name!r} (connect: a new one; disconnect: close())"
            )
        fn = getattr(p, name)
        if inspect.isbuiltin(fn):
            return functools.partial(fn, physicsClientId=self.id)
        return fn
