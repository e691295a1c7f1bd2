"""The QP solve inside the compiled step: daqp's C entry point.

daqp_quadprog(DAQPResult*, DAQPProblem*, DAQPSettings*) is exported by the daqp wheel's
extension module. vfkit calls it from the compiled step (no Python in between) only for the
daqp versions whose struct layout it was checked against (``daqp_c_ready``); any other
version takes the Python ``daqp.Model`` path, with the same results.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types

from vfkit import daqp_abi as abi
from vfkit import fixedla as fla
from vfkit.kernel.slots import (
    DAQP_SETTINGS_WORDS,
    DAQP_STRUCT_WORDS,
    L_ADDR_PROB,
    L_ADDR_RES,
    L_ADDR_SET,
    L_AOUT,
    L_BL,
    L_BU,
    L_F,
    L_H,
    L_LAM,
    L_M,
    L_N,
    L_PROB,
    L_RES,
    L_SENSE,
    L_SETTINGS,
    L_X,
    N_SLOTS,
)

TESTED_DAQP_VERSIONS = abi.TESTED_DAQP_VERSIONS
_daqp_quadprog = types.ExternalFunction("daqp_quadprog", types.int32(types.int64, types.int64, types.int64))
_DAQP_C: bool | None = None


def _load_daqp_library() -> bool:
    try:
        from importlib.metadata import version

        import daqp
        import llvmlite.binding as llb

        if version("daqp") not in TESTED_DAQP_VERSIONS:
            return False
        llb.load_library_permanently(daqp.__file__)
        return True
    except Exception:  # noqa: BLE001 - any failure means: use the Python path
        return False


def fill_daqp_structs(slots, ib, fb, n: int, m: int) -> None:  # type: ignore[no-untyped-def]
    """Write daqp's problem, result and settings structs into the buffers by field
    (``vfkit.daqp_abi``; once per Controller: the arrays they point to never move) and
    their addresses into ``slots``."""
    import ctypes

    import daqp

    def addr_f(slot: int) -> int:
        return int(fb.ctypes.data + 8 * slots[slot])

    def addr_i(slot: int) -> int:
        return int(ib.ctypes.data + 8 * slots[slot])

    ib[slots[L_PROB] : slots[L_PROB] + DAQP_STRUCT_WORDS] = 0
    ib[slots[L_RES] : slots[L_RES] + DAQP_STRUCT_WORDS] = 0
    fb[slots[L_SETTINGS] : slots[L_SETTINGS] + DAQP_SETTINGS_WORDS] = 0.0
    # n, m (the n simple bounds and the m rows), ms = n simple bounds
    abi.write_problem(
        addr_i(L_PROB), n, n + m, n, addr_f(L_H), addr_f(L_F), addr_f(L_AOUT), addr_f(L_BU),
        addr_f(L_BL), addr_i(L_SENSE),
    )
    abi.write_result(addr_i(L_RES), addr_f(L_X), addr_f(L_LAM))
    abi.default_settings(ctypes.CDLL(daqp.__file__), addr_f(L_SETTINGS))
    slots[L_ADDR_PROB], slots[L_ADDR_RES] = addr_i(L_PROB), addr_i(L_RES)
    slots[L_ADDR_SET] = addr_f(L_SETTINGS)


def set_primal_tol(slots, fb, tol: float) -> None:  # type: ignore[no-untyped-def]
    fb[slots[L_SETTINGS] + abi.SET_PRIMAL_TOL_WORD] = tol  # DAQPSettings.primal_tol


_RES_EXITFLAG_WORD, _RES_EXITFLAG_SHIFT = abi.RES_EXITFLAG_WORD, abi.RES_EXITFLAG_SHIFT
_RES_ITER_WORD, _RES_ITER_SHIFT = abi.RES_ITER_WORD, abi.RES_ITER_SHIFT
RES_SOLVE_TIME_WORD, RES_SETUP_TIME_WORD = abi.RES_SOLVE_TIME_WORD, abi.RES_SETUP_TIME_WORD


@njit(cache=True)
def _int32_field(word, shift):  # type: ignore[no-untyped-def]
    """The signed int32 at bit ``shift`` of the int64 ``word``."""
    e = (word >> shift) & 0xFFFFFFFF
    if e >= 0x80000000:
        e -= 0x100000000
    return e


@njit(cache=True)
def _exitflag(slots, ib):  # type: ignore[no-untyped-def]
    """DAQPResult.exitflag and .iter (``vfkit.daqp_abi``)."""
    res = slots[L_RES]
    return (
        _int32_field(ib[res + _RES_EXITFLAG_WORD], _RES_EXITFLAG_SHIFT),
        _int32_field(ib[res + _RES_ITER_WORD], _RES_ITER_SHIFT),
    )


@njit(cache=True)
def solve_entry(slots, ib, fb):  # type: ignore[no-untyped-def]
    """daqp_quadprog on the buffers' QP; returns (exitflag, iterations)."""
    n, m = slots[L_N], slots[L_M]
    for i in range(slots[L_SENSE], slots[L_SENSE] + (n + m + 1) // 2):
        ib[i] = 0
    _daqp_quadprog(slots[L_ADDR_RES], slots[L_ADDR_PROB], slots[L_ADDR_SET])
    return _exitflag(slots, ib)



@njit(cache=True)
def as_double(word):  # type: ignore[no-untyped-def]
    """The float64 whose bits are the int64 ``word``."""
    a = np.empty(1, dtype=np.int64)
    a[0] = word
    return a.view(np.float64)[0]


def daqp_c_ready() -> bool:
    """True when the compiled step may call daqp's C entry point: a tested daqp version,
    its library loaded, and a check QP solved through it equal to ``daqp.solve``."""
    global _DAQP_C
    if _DAQP_C is not None:
        return _DAQP_C
    ok = _load_daqp_library()
    if ok:
        try:
            ok = _self_check()
        except Exception:  # noqa: BLE001
            ok = False
    _DAQP_C = ok
    return ok


def _self_check() -> bool:
    import daqp

    rng = np.random.default_rng(0)
    n, m = 4, 3
    slots = np.zeros(N_SLOTS, dtype=np.int64)
    slots[L_N], slots[L_M] = n, m
    fs = {L_H: n * n, L_F: n, L_AOUT: m * n, L_BU: n + m, L_BL: n + m, L_X: n, L_LAM: n + m,
          L_SETTINGS: DAQP_SETTINGS_WORDS}
    off = 0
    for k, v in fs.items():
        slots[k] = off
        off += v
    fb = np.zeros(off)
    slots[L_PROB], slots[L_RES], slots[L_SENSE] = 0, DAQP_STRUCT_WORDS, 2 * DAQP_STRUCT_WORDS
    ib = np.zeros(2 * DAQP_STRUCT_WORDS + (n + m + 1) // 2, dtype=np.int64)
    fill_daqp_structs(slots, ib, fb, n, m)
    settings = abi.DAQPSettings.from_address(int(fb.ctypes.data + 8 * slots[L_SETTINGS]))
    if not abi.layout_matches(settings, daqp.Model().settings):
        return False  # the declared struct is not this library's
    set_primal_tol(slots, fb, 1e-10)
    M = rng.normal(size=(n, n))
    H = fla.matmul(M, M.T) + n * np.eye(n)
    f = rng.normal(size=n)
    A = rng.normal(size=(m, n))
    bu = np.concatenate((np.full(n, 0.3), rng.uniform(-0.2, 0.2, m)))
    bl = np.concatenate((np.full(n, -0.3), np.full(m, -1e30)))
    for slot, arr in ((L_H, H.ravel()), (L_F, f), (L_AOUT, A.ravel()), (L_BU, bu), (L_BL, bl)):
        fb[slots[slot] : slots[slot] + arr.size] = arr
    e, _ = solve_entry(slots, ib, fb)
    x_ref, _, e_ref, info = daqp.solve(H, f, A, bu, bl, np.zeros(n + m, dtype=np.int32), primal_tol=1e-10)
    x = fb[slots[L_X] : slots[L_X] + n]
    lam = fb[slots[L_LAM] : slots[L_LAM] + n + m]
    return bool(
        e == e_ref and np.allclose(x, x_ref, atol=1e-12) and np.allclose(lam, info["lam"], atol=1e-12)
    )
