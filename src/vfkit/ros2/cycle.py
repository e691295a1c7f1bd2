"""The live node's per-cycle arithmetic on its outgoing messages, compiled (numba).

Each cycle the node turns the step's q_dot into the two arms' commands and the feedback
forces into the masters' wrenches. Done with numpy on 6-element arrays and ``struct`` that
was a few dozen small calls a cycle, each slow in a loop that runs once a millisecond with
its caches cold; here it is one compiled call writing straight into the messages' buffers
(``fastcdr.Frame``), which are then handed to Cyclone as they are. ``tests/test_ros2_cycle.py``
checks both against the plain formulas.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def advance(q_cmd, q, q_dot, dt, positions, n1, out1, out2):  # type: ignore[no-untyped-def]
    """One cycle's commands of both arms into ``out1`` (arm 1, the first ``n1`` joints) and
    ``out2``: the joint velocities, or (``positions``) the commanded positions advanced by
    ``dt q_dot`` (``q_cmd``, updated in place). A q_dot with any non-finite entry is taken
    as zero (never published). Returns (arm 1's lag, arm 2's lag, finite): the largest
    |commanded - measured ``q``| of each arm (0 for velocities)."""
    finite = True
    for i in range(q_dot.size):
        if not math.isfinite(q_dot[i]):
            finite = False
    lag1 = 0.0
    lag2 = 0.0
    for i in range(q_dot.size):
        v = q_dot[i] if finite else 0.0
        d = 0.0
        if positions:
            v = q_cmd[i] + dt * v
            q_cmd[i] = v
            d = abs(v - q[i])
        if i < n1:
            out1[i] = v
            lag1 = max(lag1, d)
        else:
            out2[i - n1] = v
            lag2 = max(lag2, d)
    return lag1, lag2, finite


@njit(cache=True)
def put_finite(dst, src):  # type: ignore[no-untyped-def]
    """dst[:] = src when every entry of src is finite (True), else dst untouched (False)."""
    for i in range(src.size):
        if not math.isfinite(src[i]):
            return False
    for i in range(src.size):
        dst[i] = src[i]
    return True


def warm_up() -> None:
    """Load the compiled code before a loop starts (numba's first call per function)."""
    z = np.zeros(12)
    o1, o2 = np.zeros(6), np.zeros(6)
    advance(z.copy(), z, z, 1e-3, True, 6, o1, o2)
    advance(z.copy(), z, z, 1e-3, False, 6, o1, o2)
    put_finite(np.zeros(3), np.zeros(3))
