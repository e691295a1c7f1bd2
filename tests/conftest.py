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


def check_distance_fd(ws, con, rng: np.random.Generator, n: int, *, spread: float = 0.3, h: float = 1e-7) -> None:
    """A VFI constraint's Jacobian blocks against central differences of its distance, at
    ``n`` random configurations inside the joint limits (none on a closest-point switch of
    the shaft segments, where the distance is not differentiable)."""
    from vfkit.distances import closest_parameters

    def states(q):
        return ws.robots[0].state(q[:6]), ws.robots[1].state(q[6:])

    lo = np.concatenate([r.q_min for r in ws.robots])
    hi = np.concatenate([r.q_max for r in ws.robots])
    done = 0
    while done < n:
        q = np.clip(ws.q0 + rng.normal(scale=spread, size=12), lo, hi)
        st = states(q)
        s, u = closest_parameters(st[0].shaft_start, st[0].t, st[1].shaft_start, st[1].t)
        if any(0.0 < abs(v - b) < 1e-3 for v in (s, u) for b in (0.0, 1.0)):
            continue
        _, blocks, _ = con.distance(st, 0.3)
        J = np.zeros(12)
        for arm, Jb in blocks:
            J[6 * arm : 6 * arm + 6] = Jb
        fd = np.zeros(12)
        for j in range(12):
            dq = np.zeros(12)
            dq[j] = h
            fd[j] = (con.distance(states(q + dq), 0.3)[0] - con.distance(states(q - dq), 0.3)[0]) / (2 * h)
        np.testing.assert_allclose(J, fd, atol=1e-6, err_msg=con.name)
        done += 1
