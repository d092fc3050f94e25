"""A fixed camera on the bookshelf scene, for the env's `rgb_array` rendering."""

from __future__ import annotations

import numpy as np

from hap_gym.config.spec import ShelfSpec
from hap_gym.scene.client import PhysicsClient, p


def camera_image(
    client: PhysicsClient, shelf: ShelfSpec, width: int = 640, height: int = 480
) -> np.ndarray:
    """An RGB image (height, width, 3) uint8 of the scene from a camera beside the robot, looking
    at the middle of the shelf's front (PyBullet's software renderer)."""
    target = [shelf.front_x, shelf.center_y, shelf.bottom_z + shelf.height / 2]
    eye = [target[0] - 1.6, target[1] - 1.3, target[2] + 0.9]
    view = client.computeViewMatrix(eye, target, [0, 0, 1])
    proj = client.computeProjectionMatrixFOV(50, width / height, 0.05, 10.0)
    img = client.getCameraImage(width, height, view, proj, renderer=p.ER_TINY_RENDERER)[2]
    return np.asarray(img, dtype=np.uint8).reshape(height, width, 4)[..., :3].copy()
