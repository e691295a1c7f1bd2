"""The geometry shared by the compiled kernel, the reference path and the metrics (numba).

One definition of each formula that more than one place needs:

* ``closest_parameters``: the closest points of two segments (Ericson, Real-Time Collision
  Detection, 5.1.9), with the one near-parallel threshold ``SEG_EPS``; the shaft-shaft row,
  ``distances.segment_to_segment`` and the trial metrics (``closest_parameters_rows``) use it.
* ``PARALLEL_SIN2_THRESHOLD``: below this |l1 x l2|^2 two lines are parallel (line-line row).
* ``motion``: the translation o(t) = v t + a sin(2 pi f t) of a moving workspace primitive
  (``constraints.pairs.Motion``) and its rate.
* ``point_or_tooltip``: a row's second point, a moving workspace point or arm b's tooltip.
* ``plane_offset``: d(t) = d0 + d_rate t + A sin(2 pi f t) of a moving plane and its rate.
* ``normal_basis``: two unit directions normal to a shaft (the entry-point speed rows).

Every function is compiled (``cache=True``) and called by the kernel's row types
(``vfkit.rowtypes``); Python callers use ``python_twin(f)``, the same source run as plain
Python (``f.py_func`` with the compiled helpers it calls replaced by theirs), so the two
paths evaluate one text. An arm's geometry vector (``G_*`` offsets) is the 12 floats t, l,
m, s (tooltip, shaft direction, moment t x l, shaft start t - L l): ``kernel.S[arm,
S_T:S_K]`` in the kernel, ``RobotState.geom`` flattened in Python.
"""

from __future__ import annotations

import math
import types as pytypes
from typing import Any

import numpy as np
from numba import njit
from numba.core.registry import CPUDispatcher

#: offsets into an arm's geometry vector: tooltip t, shaft direction l, moment m, shaft start s
G_T, G_L, G_M, G_S = 0, 3, 6, 9
G_SIZE = 12

#: Squared segment-length product below which two segments are treated as parallel when
#: solving for their closest points (the relative test denom <= SEG_EPS |d1|^2 |d2|^2)
SEG_EPS = 1e-18
#: squared length (m^2) at or below which a segment is taken as a point
SEG_POINT = 1e-300
#: Below this value of |l1 x l2|^2 (sin^2 of the angle) two lines are treated as parallel.
#: 1e-12 = (1e-6 rad)^2: the non-parallel Jacobian's 1/sin factor stays under 1e6.
PARALLEL_SIN2_THRESHOLD = 1e-12


@njit(cache=True)
def closest_parameters(a1x, a1y, a1z, b1x, b1y, b1z, a2x, a2y, a2z, b2x, b2y, b2z):  # type: ignore[no-untyped-def]
    """Parameters s, u in [0, 1] of the closest points a1 + s (b1 - a1), a2 + u (b2 - a2)
    of two segments (Ericson, Real-Time Collision Detection, 5.1.9). Near-parallel
    (denom <= SEG_EPS a e) any s gives a closest pair: s = 0. A segment of (near) zero
    length (squared length <= SEG_POINT) is its first point."""
    d1x, d1y, d1z = b1x - a1x, b1y - a1y, b1z - a1z
    d2x, d2y, d2z = b2x - a2x, b2y - a2y, b2z - a2z
    rx, ry, rz = a1x - a2x, a1y - a2y, a1z - a2z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    c = d1x * rx + d1y * ry + d1z * rz
    if a <= SEG_POINT or e <= SEG_POINT:  # a point and a segment, or two points
        if a <= SEG_POINT and e <= SEG_POINT:
            return 0.0, 0.0
        if a <= SEG_POINT:
            return 0.0, min(max(f / e, 0.0), 1.0)
        return min(max(-c / a, 0.0), 1.0), 0.0
    b = d1x * d2x + d1y * d2y + d1z * d2z
    denom = a * e - b * b
    if denom > SEG_EPS * a * e:
        s = min(max((b * f - c * e) / denom, 0.0), 1.0)
    else:
        s = 0.0
    u = (b * s + f) / e
    if u < 0.0:
        u = 0.0
        s = min(max(-c / a, 0.0), 1.0)
    elif u > 1.0:
        u = 1.0
        s = min(max((b - c) / a, 0.0), 1.0)
    return s, u


@njit(cache=True)
def closest_parameters_rows(p0, p1, q0, q1, s_out, u_out):  # type: ignore[no-untyped-def]
    """``closest_parameters`` row-wise for N x 3 segment end points (the trial metrics)."""
    for k in range(p0.shape[0]):
        s_out[k], u_out[k] = closest_parameters(
            p0[k, 0], p0[k, 1], p0[k, 2], p1[k, 0], p1[k, 1], p1[k, 2],
            q0[k, 0], q0[k, 1], q0[k, 2], q1[k, 0], q1[k, 1], q1[k, 2],
        )


@njit(cache=True, inline="always")
def motion(p, off, t):  # type: ignore[no-untyped-def]
    """The translation o(t) = v t + a sin(2 pi f t) of a workspace primitive and its rate,
    from the 7 floats v (3), a (3), f at p[off:] (constraints.pairs.Motion.params)."""
    w = 2.0 * math.pi * p[off + 6]
    sn = math.sin(w * t)
    cw = w * math.cos(w * t)
    ox = p[off] * t + p[off + 3] * sn
    oy = p[off + 1] * t + p[off + 4] * sn
    oz = p[off + 2] * t + p[off + 5] * sn
    vx = p[off] + p[off + 3] * cw
    vy = p[off + 1] + p[off + 4] * cw
    vz = p[off + 2] + p[off + 5] * cw
    return ox, oy, oz, vx, vy, vz


@njit(cache=True, inline="always")
def point_or_tooltip(p, off_point, off_motion, gb, flag, t):  # type: ignore[no-untyped-def]
    """The second point primitive of a row and its velocity: the workspace point
    p[off_point:] moved by ``motion`` (p[off_motion:]) with flag 0, arm b's tooltip
    (geometry vector ``gb``, velocity 0: it is driven by the QP) with flag 1."""
    if flag == 1:
        return gb[G_T], gb[G_T + 1], gb[G_T + 2], 0.0, 0.0, 0.0
    ox, oy, oz, vx, vy, vz = motion(p, off_motion, t)
    return p[off_point] + ox, p[off_point + 1] + oy, p[off_point + 2] + oz, vx, vy, vz


@njit(cache=True, inline="always")
def plane_offset(d0, amp, freq, d_rate, t):  # type: ignore[no-untyped-def]
    """(d(t), d_dot(t)) of a moving plane, d(t) = d0 + d_rate t + amp sin(2 pi freq t)."""
    w = 2.0 * math.pi * freq
    return d0 + d_rate * t + amp * math.sin(w * t), d_rate + amp * w * math.cos(w * t)


@njit(cache=True, inline="always")
def normal_basis(lx, ly, lz, second):  # type: ignore[no-untyped-def]
    """A unit direction u normal to the unit l (``second`` = 0), or v = l x u (``second`` = 1)."""
    if abs(lx) < 0.9:
        bx, by, bz = 0.0, -lz, ly  # l x (1, 0, 0)
    else:
        bx, by, bz = lz, 0.0, -lx  # l x (0, 1, 0)
    nb = math.sqrt(bx * bx + by * by + bz * bz)
    ux, uy, uz = bx / nb, by / nb, bz / nb
    if second == 1:
        return ly * uz - lz * uy, lz * ux - lx * uz, lx * uy - ly * ux
    return ux, uy, uz


# -- the same source as plain Python -----------------------------------------------------------
_TWINS: dict[int, pytypes.FunctionType] = {}


def python_twin(fn: Any) -> pytypes.FunctionType:
    """The plain-Python function of the compiled ``fn``: its ``py_func`` with every compiled
    function it names replaced by that function's twin (recursively). Called with tuples and
    lists of Python floats it runs at Python's scalar speed and evaluates the same text as
    the kernel (no numba dispatch, no per-type compilation)."""
    key = id(fn)
    if key in _TWINS:
        return _TWINS[key]
    py = fn.py_func
    glb = dict(py.__globals__)
    twin = pytypes.FunctionType(py.__code__, glb, py.__name__, py.__defaults__, py.__closure__)
    _TWINS[key] = twin
    for name in py.__code__.co_names:
        val = glb.get(name)
        if isinstance(val, CPUDispatcher):
            glb[name] = python_twin(val)
        elif isinstance(val, pytypes.ModuleType):
            glb[name] = _TwinModule(val)
    return twin


class _TwinModule:
    """A module seen through ``python_twin``: its compiled functions as their twins."""

    def __init__(self, mod: pytypes.ModuleType) -> None:
        self._mod = mod

    def __getattr__(self, name: str) -> Any:
        val = getattr(self._mod, name)
        if isinstance(val, CPUDispatcher):
            val = python_twin(val)
        setattr(self, name, val)
        return val


def closest_parameters_py(a1: Any, b1: Any, a2: Any, b2: Any) -> tuple[float, float]:
    """``closest_parameters`` of four 3-vectors, in Python."""
    return _closest_py(*_f3(a1), *_f3(b1), *_f3(a2), *_f3(b2))  # type: ignore[no-any-return]


def _f3(v: Any) -> tuple[float, float, float]:
    return v if type(v) is tuple else tuple(np.asarray(v, dtype=float).tolist())  # type: ignore[return-value]


_closest_py = python_twin(closest_parameters)
