"""daqp's C structs, declared field by field (ctypes), for the compiled step's own solve.

The compiled step calls ``daqp_quadprog(DAQPResult*, DAQPProblem*, DAQPSettings*)`` from
inside numba (``vfkit.kernel``), on structs that live in the controller's int and float
buffers. Python writes them once per controller through these declarations
(``DAQPProblem.from_address(...)``, by field name), and the kernel reads the result by the
offsets derived here (``RES_*``), never by integer positions written by hand.

The declarations are daqp 0.11.0's (``include/types.h``, ``include/api.h``). The kernel uses
its C entry point only for a tested daqp version whose default settings, read through
``DAQPSettings``, equal the Python binding's (``layout_matches``) and whose check QP solves
equal to ``daqp.solve`` (``kernel.daqp_c_ready``); anything else takes the ``daqp.Model``
path, with the same results. (numba: compiled constants; this file's offsets are frozen
into the kernel, so it is part of the compiled-code cache key, ``vfkit.numba_cache``.)
"""

from __future__ import annotations

import ctypes
from ctypes import POINTER, c_double, c_int

#: the daqp versions these declarations were checked against
TESTED_DAQP_VERSIONS = ("0.11.0",)


class DAQPProblem(ctypes.Structure):
    """min 1/2 x'Hx + f'x s.t. blower <= [x; A x] <= bupper; the first ``ms`` of the ``m``
    bounds are simple bounds on x (row-major A of m - ms rows)."""

    _fields_ = [
        ("n", c_int), ("m", c_int), ("ms", c_int),
        ("H", POINTER(c_double)), ("f", POINTER(c_double)), ("A", POINTER(c_double)),
        ("bupper", POINTER(c_double)), ("blower", POINTER(c_double)),
        ("sense", POINTER(c_int)), ("bin_ids", POINTER(c_int)), ("nb", c_int),
    ]


class DAQPResult(ctypes.Structure):
    _fields_ = [
        ("x", POINTER(c_double)), ("lam", POINTER(c_double)), ("fval", c_double),
        ("soft_slack", c_double), ("exitflag", c_int), ("iter", c_int), ("nodes", c_int),
        ("solve_time", c_double), ("setup_time", c_double),
    ]


class DAQPSettings(ctypes.Structure):
    _fields_ = [
        ("primal_tol", c_double), ("dual_tol", c_double), ("zero_tol", c_double),
        ("pivot_tol", c_double), ("progress_tol", c_double), ("cycle_tol", c_int),
        ("iter_limit", c_int), ("fval_bound", c_double), ("eps_prox", c_double),
        ("eta_prox", c_double), ("rho_soft", c_double),
        ("rel_subopt", c_double), ("abs_subopt", c_double), ("sing_tol", c_double),
        ("refactor_tol", c_double), ("time_limit", c_double),
        # then int fields (eq_reduction, presolve) that vfkit neither reads nor writes: their
        # defaults are daqp_default_settings' own (the binding's presolve default differs)
    ]


def _word_and_shift(struct: type[ctypes.Structure], field: str) -> tuple[int, int]:
    """The 8-byte word holding ``field`` and the field's bit shift in it (little-endian)."""
    off = getattr(struct, field).offset
    return off // 8, 8 * (off % 8)


def _word(struct: type[ctypes.Structure], field: str) -> int:
    word, shift = _word_and_shift(struct, field)
    assert shift == 0, f"{struct.__name__}.{field} is not 8-byte aligned"
    return word


#: words reserved for the problem and result structs and the settings struct (their sizes
#: rounded up, with room for a later version's trailing fields, which stay zero)
STRUCT_WORDS = 32
SETTINGS_WORDS = 64
assert ctypes.sizeof(DAQPProblem) <= 8 * STRUCT_WORDS and ctypes.sizeof(DAQPResult) <= 8 * STRUCT_WORDS
assert ctypes.sizeof(DAQPSettings) <= 8 * SETTINGS_WORDS

#: DAQPResult fields the kernel reads: (word, bit shift) of the int32 exitflag and iter,
#: the words of the float64 solve and setup times
RES_EXITFLAG_WORD, RES_EXITFLAG_SHIFT = _word_and_shift(DAQPResult, "exitflag")
RES_ITER_WORD, RES_ITER_SHIFT = _word_and_shift(DAQPResult, "iter")
RES_SOLVE_TIME_WORD = _word(DAQPResult, "solve_time")
RES_SETUP_TIME_WORD = _word(DAQPResult, "setup_time")
#: DAQPSettings.primal_tol's word in the settings struct
SET_PRIMAL_TOL_WORD = _word(DAQPSettings, "primal_tol")


def _ptr(addr: int, kind: type) -> ctypes._Pointer:  # type: ignore[type-arg]
    return ctypes.cast(ctypes.c_void_p(addr), POINTER(kind))


def write_problem(addr: int, n: int, m_total: int, ms: int, H: int, f: int, A: int,
                  bupper: int, blower: int, sense: int) -> None:
    """Fill the DAQPProblem at ``addr`` (zeroed memory) with sizes and array addresses."""
    p = DAQPProblem.from_address(addr)
    p.n, p.m, p.ms = n, m_total, ms
    p.H, p.f, p.A = _ptr(H, c_double), _ptr(f, c_double), _ptr(A, c_double)
    p.bupper, p.blower, p.sense = _ptr(bupper, c_double), _ptr(blower, c_double), _ptr(sense, c_int)


def write_result(addr: int, x: int, lam: int) -> None:
    """Point the DAQPResult at ``addr`` (zeroed memory) at the solution arrays."""
    r = DAQPResult.from_address(addr)
    r.x, r.lam = _ptr(x, c_double), _ptr(lam, c_double)


def default_settings(library: ctypes.CDLL, addr: int) -> DAQPSettings:
    """daqp's defaults written by ``daqp_default_settings`` into the struct at ``addr``."""
    library.daqp_default_settings(ctypes.c_void_p(addr))
    return DAQPSettings.from_address(addr)


def layout_matches(settings: DAQPSettings, python_defaults: dict[str, float]) -> bool:
    """Whether every declared settings field holds the Python binding's default value (the
    binding's ``daqp.Model().settings``): the declaration agrees with the library's struct."""
    for name, *_ in DAQPSettings._fields_:
        if name in python_defaults and getattr(settings, name) != python_defaults[name]:
            return False
    return True
