"""Small linear algebra in a fixed order of operations: the same bits on every CPU.

numpy hands ``a @ b``, ``np.dot``, ``np.linalg.norm`` of a vector, ``np.linalg.solve`` and
``pinv`` to OpenBLAS, which picks a kernel for the CPU it runs on (``OPENBLAS_CORETYPE``
overrides it): an AVX2 kernel sums a dot product in another order than an SSE one, so the
last bit of a result, and after a few thousand closed-loop steps the trajectory, depends on
the machine. vfkit's step path (workspace set-up and inverse kinematics, both controller
backends' Python parts, the teleoperation mapping, the force feedback, the operator models
and the metrics) uses these functions instead: plain loops, compiled by numba without
fast-math (no reassociation, no fused multiply-add), summed left to right. On the sizes
vfkit uses (3-vectors, 4x4, 6x12, 40x12) they are as fast as numpy's calls or faster.

``tests/test_determinism.py`` runs closed loops and a study under several OpenBLAS core
types and checks the bits; ``tests/test_fixed_order.py`` forbids BLAS calls in the step
path's modules. See ``docs/controller.md`` ("The same results on every machine").
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

Array = np.ndarray


@njit(cache=True)
def _dot(a, b):  # type: ignore[no-untyped-def]
    n = a.shape[0]
    if b.shape[0] != n:
        raise ValueError("dot: the vectors differ in length")
    acc = 0.0
    for i in range(n):
        acc += a[i] * b[i]
    return acc


@njit(cache=True)
def _matvec(M, v):  # type: ignore[no-untyped-def]
    r, c = M.shape
    if v.shape[0] != c:
        raise ValueError("matvec: matrix columns and vector length differ")
    out = np.empty(r)
    for i in range(r):
        acc = 0.0
        for j in range(c):
            acc += M[i, j] * v[j]
        out[i] = acc
    return out


@njit(cache=True)
def _vecmat(v, M):  # type: ignore[no-untyped-def]
    r, c = M.shape
    if v.shape[0] != r:
        raise ValueError("vecmat: vector length and matrix rows differ")
    out = np.zeros(c)
    for i in range(r):
        vi = v[i]
        for j in range(c):
            out[j] += vi * M[i, j]
    return out


@njit(cache=True)
def _matmul(A, B):  # type: ignore[no-untyped-def]
    r, k = A.shape
    k2, c = B.shape
    if k2 != k:
        raise ValueError("matmul: inner dimensions differ")
    out = np.zeros((r, c))
    for i in range(r):
        for p in range(k):
            a = A[i, p]
            if a != 0.0:
                for j in range(c):
                    out[i, j] += a * B[p, j]
    return out


@njit(cache=True)
def _gram(A):  # type: ignore[no-untyped-def]
    """A^T A."""
    r, c = A.shape
    out = np.zeros((c, c))
    for p in range(r):
        for i in range(c):
            a = A[p, i]
            if a != 0.0:
                for j in range(c):
                    out[i, j] += a * A[p, j]
    return out


@njit(cache=True)
def _solve(A, B):  # type: ignore[no-untyped-def]
    """X with A X = B (B 2-D): Gaussian elimination with partial pivoting."""
    n = A.shape[0]
    M = A.copy()
    X = B.copy()
    m = X.shape[1]
    for k in range(n):
        p = k
        best = abs(M[k, k])
        for i in range(k + 1, n):
            if abs(M[i, k]) > best:
                best = abs(M[i, k])
                p = i
        if best == 0.0:
            raise ValueError("solve: the matrix is singular")
        if p != k:
            for j in range(n):
                M[k, j], M[p, j] = M[p, j], M[k, j]
            for j in range(m):
                X[k, j], X[p, j] = X[p, j], X[k, j]
        for i in range(k + 1, n):
            f = M[i, k] / M[k, k]
            if f != 0.0:
                for j in range(k, n):
                    M[i, j] -= f * M[k, j]
                for j in range(m):
                    X[i, j] -= f * X[k, j]
    for k in range(n - 1, -1, -1):
        for j in range(m):
            acc = X[k, j]
            for i in range(k + 1, n):
                acc -= M[k, i] * X[i, j]
            X[k, j] = acc / M[k, k]
    return X


_F64 = np.dtype(np.float64)


def _f64(a: Any) -> Array:
    """``a`` as a float64 array (numba would compile another loop for each other type)."""
    if type(a) is np.ndarray and a.dtype == _F64:
        return a
    return np.asarray(a, dtype=np.float64)


def dot(a: Any, b: Any) -> float:
    """a . b of two vectors, summed left to right."""
    return float(_dot(_f64(a), _f64(b)))


def norm(v: Any) -> float:
    """The Euclidean norm of a vector."""
    v = _f64(v)
    return math.sqrt(_dot(v, v))


def unit(v: Any) -> Array:
    """v / |v| (a zero vector gives inf/nan, as numpy does; callers check first)."""
    v = _f64(v)
    return v / math.sqrt(_dot(v, v))  # type: ignore[no-any-return]


def matvec(M: Any, v: Any) -> Array:
    """M v."""
    return _matvec(_f64(M), _f64(v))  # type: ignore[no-any-return]


def vecmat(v: Any, M: Any) -> Array:
    """v^T M (numpy's ``v @ M``)."""
    return _vecmat(_f64(v), _f64(M))  # type: ignore[no-any-return]


def matmul(A: Any, B: Any) -> Array:
    """A B of two matrices."""
    return _matmul(_f64(A), _f64(B))  # type: ignore[no-any-return]


def gram(A: Any) -> Array:
    """A^T A."""
    return _gram(_f64(A))  # type: ignore[no-any-return]


def solve(A: Any, b: Any) -> Array:
    """x with A x = b for a square, nonsingular A (b a vector or a matrix); ValueError when
    A is singular."""
    A = _f64(A)
    b = _f64(b)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or b.ndim not in (1, 2) or b.shape[0] != A.shape[0]:
        raise ValueError(f"solve: A of shape {A.shape} and b of shape {b.shape}")
    if b.ndim == 1:
        return _solve(A, b.reshape(-1, 1))[:, 0]  # type: ignore[no-any-return]
    return _solve(A, b)  # type: ignore[no-any-return]


def row_norms(M: Any) -> Array:
    """|M_k| for each row k."""
    M = _f64(M)
    return np.sqrt((M * M).sum(axis=1))


def row_dots(A: Any, B: Any) -> Array:
    """A_k . B_k for each row k (numpy's ``einsum("ij,ij->i", A, B)``), by numpy's
    element-wise product and its sum, which use no BLAS."""
    return (_f64(A) * _f64(B)).sum(axis=1)  # type: ignore[no-any-return]


# -- element-wise functions through the C library, not numpy's CPU-dispatched loops ----------
# numpy evaluates np.sin, np.exp, np.power ... on float64 arrays with SIMD loops chosen for
# the CPU (AVX-512 machines take other loops, and other bits, than AVX2 ones); these call
# the C library's scalar functions, element by element, as ``math`` does.


@njit(cache=True)
def _sin_flat(x, out):  # type: ignore[no-untyped-def]
    for i in range(x.shape[0]):
        out[i] = math.sin(x[i])


@njit(cache=True)
def _powers(a, n, out):  # type: ignore[no-untyped-def]
    for k in range(n):
        out[k] = math.pow(a, float(k + 1))


def sin(x: Any) -> Array:
    """sin of every element (the C library's sin, as ``math.sin``)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    out = np.empty_like(x)
    _sin_flat(x.reshape(-1), out.reshape(-1))
    return out


def powers(a: float, n: int) -> Array:
    """[a^1, a^2, ..., a^n] (the C library's pow, as ``math.pow``)."""
    out = np.empty(int(n))
    _powers(float(a), int(n), out)
    return out
