"""Small numpy quaternion helpers (scalar first, h = h1 + i h2 + j h3 + k h4).

These are the matrix forms of dqrobotics' Hamilton operators, used on the hot path where
building DQ objects would cost more than the arithmetic itself.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vfkit import fixedla as fla

Array = NDArray[np.float64]


def hamiplus4(a: Array) -> Array:
    """H+(a), so that vec4(a b) = H+(a) vec4(b)."""
    a0, a1, a2, a3 = a
    return np.array(
        [[a0, -a1, -a2, -a3], [a1, a0, -a3, a2], [a2, a3, a0, -a1], [a3, -a2, a1, a0]]
    )


def haminus4(b: Array) -> Array:
    """H-(b), so that vec4(a b) = H-(b) vec4(a)."""
    b0, b1, b2, b3 = b
    return np.array(
        [[b0, -b1, -b2, -b3], [b1, b0, b3, -b2], [b2, -b3, b0, b1], [b3, b2, -b1, b0]]
    )


def conj(a: Array) -> Array:
    return np.array([a[0], -a[1], -a[2], -a[3]])


def qmul(a: Array, b: Array) -> Array:
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return np.array(
        [
            a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
        ]
    )


def rotation_matrix(r: Array) -> Array:
    """Rotation matrix of the unit quaternion r."""
    w, x, y, z = r
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def from_matrix(R: Array) -> Array:
    """Unit quaternion (w first, w >= 0) of a rotation matrix."""
    m = np.asarray(R, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array([(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s])
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array([(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array([(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s])
    q = fla.unit(q)
    return q if q[0] >= 0 else -q


def axis_angle(axis: ArrayLike, angle: float) -> Array:
    a = np.asarray(axis, dtype=float)
    a = fla.unit(a)
    return np.concatenate(([math.cos(angle / 2)], math.sin(angle / 2) * a))
