"""daqp's C structs as vfkit declares them (vfkit.daqp_abi) against the library itself: the
offsets the compiled step reads, the defaults daqp_default_settings writes through the
declaration, and the check that refuses a declaration that is not the library's."""

from __future__ import annotations

import ctypes

import daqp
import numpy as np

from vfkit import daqp_abi as abi
from vfkit import kernel as kn
from vfkit.kernel import daqp_c


def test_the_result_fields_the_kernel_reads_sit_where_the_declaration_says():
    # x, lam (pointers), fval, soft_slack (doubles), then the int32 exitflag and iter
    assert (abi.RES_EXITFLAG_WORD, abi.RES_EXITFLAG_SHIFT) == (4, 0)
    assert (abi.RES_ITER_WORD, abi.RES_ITER_SHIFT) == (4, 32)
    assert (abi.RES_SOLVE_TIME_WORD, abi.RES_SETUP_TIME_WORD) == (6, 7)
    assert abi.SET_PRIMAL_TOL_WORD == 0
    buf = np.zeros(abi.STRUCT_WORDS, dtype=np.int64)
    r = abi.DAQPResult.from_address(buf.ctypes.data)
    r.exitflag, r.iter, r.solve_time = -3, 17, 0.25
    w = int(buf[abi.RES_EXITFLAG_WORD])
    assert daqp_c._int32_field(w, abi.RES_EXITFLAG_SHIFT) == -3
    assert daqp_c._int32_field(int(buf[abi.RES_ITER_WORD]), abi.RES_ITER_SHIFT) == 17
    assert buf[abi.RES_SOLVE_TIME_WORD:].view(np.float64)[0] == 0.25


def test_the_declared_settings_hold_the_librarys_defaults():
    buf = np.zeros(abi.SETTINGS_WORDS)
    s = abi.default_settings(ctypes.CDLL(daqp.__file__), buf.ctypes.data)
    defaults = daqp.Model().settings
    assert abi.layout_matches(s, defaults)
    assert s.primal_tol == defaults["primal_tol"] and s.iter_limit == defaults["iter_limit"]
    wrong = dict(defaults, sing_tol=defaults["sing_tol"] * 2)  # as if a field were misplaced
    assert not abi.layout_matches(s, wrong)


def test_the_compiled_step_uses_the_c_entry_point_on_the_tested_version():
    from importlib.metadata import version

    assert kn.daqp_c_ready() == (version("daqp") in abi.TESTED_DAQP_VERSIONS)
