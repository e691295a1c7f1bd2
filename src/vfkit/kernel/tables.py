"""What the compiled step reads (numba: compiled constants): the per-arm state buffer's
layout (``S_*``), the constraint row table (``KernelRow``, packed by ``pack_rows`` into an
int table ``I_*`` and a float table ``F_*``) and the objective term table (``KernelTerm``,
``TERM_*``)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from vfkit.layout import K_ROWS
from vfkit.rowtypes import ROW_TYPES_BY_CODE
from vfkit.rowtypes.base import MAX_PARAMS

# -- the state buffer, per arm ------------------------------------------------------------
#: pose (vec8 of the tooltip frame's unit dual quaternion)
S_POSE = 0
#: tooltip t, shaft direction l, moment m = t x l, shaft start s = t - L l (3 each)
S_T = 8
S_L = 11
S_M = 14
S_S = 17
#: K = [J_t; J_l; J_m; J_r], K_ROWS x n_joints, row-major
S_K = 20


def state_size(n_joints: int) -> int:
    return S_K + K_ROWS * n_joints


# -- constraint rows: the compiled row types of vfkit.rowtypes -------------------------------
#: a row's code is its row type's (``vfkit.rowtypes``: ``ROW_TYPES[name].code``); codes from
#: ``FIRST_EXTERN_CODE`` on are types outside vfkit, called through their C entry point
N_IPAR = 9
N_FPAR = 20
# float params of a constraint row: eta, D_safe, D_safe_dot, slack, sign, then the row type's
# params (its schema, packed by RowType.pack)
F_ETA, F_DSAFE, F_DSAFE_DOT, F_SLACK, F_SIGN, F_P = 0, 1, 2, 3, 4, 5
#: int params: the row type's code, the arms, zone, residual, correction, the type's ``flag``
#: (the ``flag`` argument of its geometry), the output row, and the C entry point's address
#: for a type outside vfkit
I_OP, I_A, I_B, I_RESTRICTED, I_RESIDUAL, I_CORRECT, I_FLAG, I_OUT, I_FN = range(9)
assert N_FPAR - F_P == MAX_PARAMS

#: objective terms
TERM_POSE = 1  # PoseTracking: 7 rows over arm_a (floats: sw_t, sw_r, k_t, k_r)
TERM_GUIDE = 2  # GuidanceCylinder: 2 rows (floats: sw, r_guide^2, eta_guide)
TERM_ROWS = {TERM_POSE: 7, TERM_GUIDE: 2}


class KernelRow(NamedTuple):
    """One constraint row as the kernel sees it: ``op`` the row type's code, ``params`` its
    float parameters packed by ``RowType.pack``, ``flag`` the type's integer variant (the
    ``flag`` of its geometry; built by ``VFIConstraint.kernel_rows``)."""

    op: int
    arms: tuple[int, ...]
    restricted: bool
    use_residual: bool
    correct: bool
    eta: float
    d_safe: float
    d_safe_dot: float
    slack: float
    sign: float
    params: tuple[float, ...] = ()
    flag: int = 0


class KernelTerm(NamedTuple):
    """One objective term as the kernel sees it."""

    op: int
    arms: tuple[int, ...]
    params: tuple[float, ...]


def pack_rows(rows: list[KernelRow], out_rows: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's constraint tables; row k is written to W[out_rows[k]]."""
    ip = np.zeros((len(rows), N_IPAR), dtype=np.int64)
    fp = np.zeros((len(rows), N_FPAR))
    for k, r in enumerate(rows):
        a = r.arms[0] if r.arms else 0
        b = r.arms[1] if len(r.arms) > 1 else a
        rt = ROW_TYPES_BY_CODE.get(r.op)
        if rt is None:
            raise ValueError(f"kernel row {k}: no row type with code {r.op} (vfkit.rowtypes)")
        fn = 0 if rt.builtin else rt.extern_address()
        ip[k, :] = (
            r.op, a, b, int(r.restricted), int(r.use_residual), int(r.correct), r.flag, out_rows[k], fn,
        )
        fp[k, :5] = (r.eta, r.d_safe, r.d_safe_dot, r.slack, r.sign)
        if len(r.params) > N_FPAR - F_P:
            raise ValueError(f"kernel row {k}: at most {N_FPAR - F_P} float params")
        fp[k, F_P : F_P + len(r.params)] = r.params
    return ip, fp


def pack_terms(terms: list[KernelTerm]) -> tuple[np.ndarray, np.ndarray]:
    ip = np.zeros((len(terms), 4), dtype=np.int64)
    fp = np.zeros((len(terms), 8))
    for k, term in enumerate(terms):
        a = term.arms[0]
        b = term.arms[1] if len(term.arms) > 1 else a
        ip[k, :3] = (term.op, a, b)
        fp[k, : len(term.params)] = term.params
    return ip, fp
