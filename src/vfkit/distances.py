"""Distances between points, lines, planes and segments, with Jacobians and residuals.

Each function implements one row of docs/vfi.md section 2 ([VFI] Eqs. 22, 32, 34, 39-47,
55-56, 59) in 3-vector form: a pure quaternion's three imaginary parts. For a distance
D(q, t), dD/dt = J q_dot + zeta; ``zeta`` (the residual) collects what moving workspace
primitives contribute. Squared distances are in m^2, signed distances in m.

Every function returns ``(D, J, zeta)`` with ``J`` of shape (n,) for the arm whose
Jacobians were passed. For two arms, call it once per arm and stack the blocks; the
residual is then zero because both primitives are driven.

These are the formulas with full Jacobians, written independently of the controller's: the
rows themselves come from the compiled row types (``vfkit.rowtypes``, in coefficient form
over each arm's K), and the tests check each row type against the function here. The
shared pieces (closest points of two segments, the parallel-line threshold) are
``vfkit.geometry``'s.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from vfkit import fixedla as fla
from vfkit.geometry import PARALLEL_SIN2_THRESHOLD, closest_parameters_py
from vfkit.quat import Array

_ZERO3 = np.zeros(3)
Vec3 = Array | tuple[float, ...]


def _f3(v: Vec3) -> tuple[float, float, float]:
    """Three plain floats (numpy scalars make scalar arithmetic ~10x slower)."""
    return v if type(v) is tuple else tuple(v.tolist())  # type: ignore[union-attr,return-value]


def _cross(a: Array, b: Array) -> Array:
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _cross_rows(a: Array, J: Array) -> Array:
    """a x (each column of J), i.e. [a]x J."""
    return np.array(
        [a[1] * J[2] - a[2] * J[1], a[2] * J[0] - a[0] * J[2], a[0] * J[1] - a[1] * J[0]]
    )


def _line_offset(p: Vec3, l: Vec3, m: Vec3) -> tuple[float, float, float]:
    """e = p x l - m: the offset of point p from line (l, m), |e| its distance."""
    px, py, pz = _f3(p)
    lx, ly, lz = _f3(l)
    mx, my, mz = _f3(m)
    return py * lz - pz * ly - mx, pz * lx - px * lz - my, px * ly - py * lx - mz


def point_to_point(t: Array, J_t: Array, p: Array, p_dot: Array = _ZERO3) -> tuple[float, Array, float]:
    """D = ||t - p||^2 ([VFI] Eq. 22)."""
    e = t - p
    return fla.dot(e, e), 2.0 * fla.vecmat(e, J_t), -2.0 * fla.dot(e, p_dot)


def point_to_line(
    t: Array,
    J_t: Array,
    l: Array,
    m: Array,
    l_dot: Array = _ZERO3,
    m_dot: Array = _ZERO3,
) -> tuple[float, Array, float]:
    """Robot point t to line (l, m): D = ||t x l - m||^2 ([VFI] Eq. 32).

    d(t x l)/dq = -[l]x J_t, so J = 2 e^T (-[l]x) J_t = 2 (l x e)^T J_t with e = t x l - m.
    """
    ex, ey, ez = _line_offset(t, l, m)
    lx, ly, lz = _f3(l)
    g = np.array((ly * ez - lz * ey, lz * ex - lx * ez, lx * ey - ly * ex))
    J = 2.0 * fla.vecmat(g, J_t)
    if l_dot is _ZERO3 and m_dot is _ZERO3:
        zeta = 0.0
    else:
        v = _cross(t, l_dot) - m_dot
        zeta = 2.0 * float(v[0] * ex + v[1] * ey + v[2] * ez)
    return ex * ex + ey * ey + ez * ez, J, zeta


def line_to_point(
    l: Array, m: Array, J_l: Array, J_m: Array, p: Array, p_dot: Array = _ZERO3
) -> tuple[float, Array, float]:
    """Robot line (l, m) to point p: D = ||p x l - m||^2 ([VFI] Eq. 34).

    J = 2 e^T ([p]x J_l - J_m) = 2 ((e x p)^T J_l - e^T J_m), e = p x l - m.
    """
    ex, ey, ez = _line_offset(p, l, m)
    px, py, pz = _f3(p)
    # e^T [p]x = (e x p)^T ... since e.(p x v) = v.(e x p)
    a = np.array((ey * pz - ez * py, ez * px - ex * pz, ex * py - ey * px))
    J = 2.0 * (fla.vecmat(a, J_l) - fla.vecmat(np.array((ex, ey, ez)), J_m))
    if p_dot is _ZERO3:
        zeta = 0.0
    else:
        v = _cross(p_dot, l)
        zeta = 2.0 * float(v[0] * ex + v[1] * ey + v[2] * ez)
    return ex * ex + ey * ey + ez * ez, J, zeta


def plane_to_point(
    n: Array, d: float, J_n: Array, J_d: Array, p: Array, p_dot: Array = _ZERO3
) -> tuple[float, Array, float]:
    """Robot plane (n, d) to point p, signed: D = <p, n> - d ([VFI] Eqs. 55-56)."""
    return fla.dot(p, n) - d, fla.vecmat(p, J_n) - J_d, fla.dot(p_dot, n)


def point_to_plane(
    t: Array, J_t: Array, n: Array, d: float, n_dot: Array = _ZERO3, d_dot: float = 0.0
) -> tuple[float, Array, float]:
    """Robot point t to plane (n, d), signed: D = <t, n> - d ([VFI] Eq. 59)."""
    return fla.dot(t, n) - d, fla.vecmat(n, J_t), fla.dot(t, n_dot) - d_dot


def line_to_line(
    l1: Array,
    m1: Array,
    J_l1: Array,
    J_m1: Array,
    l2: Array,
    m2: Array,
    l2_dot: Array = _ZERO3,
    m2_dot: Array = _ZERO3,
    *,
    parallel_threshold: float = PARALLEL_SIN2_THRESHOLD,
) -> tuple[float, Array, float]:
    """Robot line 1 to workspace line 2, squared distance ([VFI] Eqs. 39-47).

    Not parallel: D = (l1.m2 + m1.l2)^2 / |l1 x l2|^2. Parallel (|l1 x l2|^2 below
    ``parallel_threshold``, instead of dqrobotics' exact test): D = |l1 x (m1 - m2 s)|^2
    with s = sign(l1.l2), the distance between two parallel lines.
    """
    c = _cross(l1, l2)
    c2 = fla.dot(c, c)
    if c2 > parallel_threshold:
        recip = fla.dot(l1, m2) + fla.dot(m1, l2)
        dr = fla.vecmat(m2, J_l1) + fla.vecmat(l2, J_m1)
        dc2 = 2.0 * fla.vecmat(_cross(l2, c), J_l1)  # d|l1 x l2|^2 = 2 c.(dl1 x l2) = 2 (l2 x c).dl1
        D = recip * recip / c2
        J = 2.0 * recip / c2 * dr - D / c2 * dc2
        dr_t = fla.dot(l1, m2_dot) + fla.dot(m1, l2_dot)
        dc2_t = 2.0 * fla.dot(c, _cross(l1, l2_dot))
        zeta = 2.0 * recip / c2 * dr_t - D / c2 * dc2_t
        return D, J, zeta
    s = 1.0 if fla.dot(l1, l2) >= 0 else -1.0
    dm = m1 - s * m2
    e = _cross(l1, dm)
    D = fla.dot(e, e)
    # de = dl1 x dm + l1 x dm1 ;  dl1 x dm = -dm x dl1
    J = 2.0 * fla.vecmat(e, -_cross_rows(dm, J_l1) + _cross_rows(l1, J_m1))
    zeta = 2.0 * fla.dot(e, _cross(l1, -s * m2_dot))
    return D, J, zeta


class SegmentDistance(NamedTuple):
    """Squared distance between two segments, the closest points and both Jacobian blocks."""

    value: float
    J1: Array
    J2: Array
    s: float
    u: float
    c1: Array
    c2: Array


def closest_parameters(a1: Vec3, b1: Vec3, a2: Vec3, b2: Vec3) -> tuple[float, float]:
    """Parameters s, u in [0, 1] of the closest points a1 + s(b1-a1), a2 + u(b2-a2)
    (``vfkit.geometry.closest_parameters``, the kernel's, run as Python)."""
    return closest_parameters_py(a1, b1, a2, b2)


def segment_to_segment(
    a1: Array, b1: Array, J_a1: Array, J_b1: Array, a2: Array, b2: Array, J_a2: Array, J_b2: Array
) -> SegmentDistance:
    """Squared distance between segments [a1, b1] (arm 1) and [a2, b2] (arm 2).

    By the envelope theorem the Jacobian of min_{s,u} |c1(s) - c2(u)|^2 is that of
    |c1 - c2|^2 with s, u held at their optimum; it equals the dispatch of dqrobotics'
    line_segment_to_line_segment_distance_jacobian (line-line, line-end or end-end) and
    has no 1/sin(angle) factor, so near-parallel shafts cannot blow it up.
    """
    s, u = closest_parameters(a1, b1, a2, b2)
    c1 = a1 + s * (b1 - a1)
    c2 = a2 + u * (b2 - a2)
    e = c1 - c2
    e2 = 2.0 * e
    J1 = (1.0 - s) * fla.vecmat(e2, J_a1) + s * fla.vecmat(e2, J_b1)
    J2 = -((1.0 - u) * fla.vecmat(e2, J_a2) + u * fla.vecmat(e2, J_b2))
    return SegmentDistance(fla.dot(e, e), J1, J2, s, u, c1, c2)
