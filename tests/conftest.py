import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def workspace():
    from vfkit.workspace import build_workspace

    return build_workspace()


def random_q(rng: np.random.Generator, robot, spread: float = 0.8) -> np.ndarray:
    """A random configuration inside the joint limits (seeded by the caller)."""
    mid = 0.5 * (robot.q_min + robot.q_max)
    half = 0.5 * (robot.q_max - robot.q_min)
    return mid + spread * half * rng.uniform(-1, 1, robot.n) * np.minimum(1.0, 1.5 / half)
