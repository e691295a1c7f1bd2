"""The two buffers of the compiled step (numba: compiled constants): the slot table
``slots`` (an int64 vector of ``N_SLOTS``: the sizes, then each part's offset into the float
buffer ``fb`` or the int buffer ``ib``, ``L_*``), the parts' sizes (``float_slots``,
``int_slots``) and the shape of the step's output S (``step_buffer_shape``).

The step is one call with a handful of arguments: numba's dispatcher spends ~0.1 us per array
argument, so the Controller's work arrays are numpy views into one float buffer and one int
buffer (``vfkit.controller.buffers``), and the entry points (``vfkit.kernel.entries``) cut
the same views from them.
"""

from __future__ import annotations

from vfkit import daqp_abi as abi
from vfkit.chain import CH_WIDTH
from vfkit.kernel.finish import servo_size
from vfkit.kernel.tables import N_FPAR, N_IPAR
from vfkit.layout import GEOM_ROWS

#: the slot table (``slots``, an int64 vector): offsets into fbuf / ibuf and the sizes
N_SLOTS = 54
(
    L_N, L_M, L_NA, L_NJMAX, L_NKROWS, L_NTERMS, L_NAROWS,
    # int buffer
    L_NJ, L_COL0, L_RIP, L_TIP,
    # float buffer
    L_DH, L_BASE, L_LEN, L_RFP, L_W, L_w, L_V, L_RATE, L_TFP, L_A, L_B, L_H, L_F, L_HC, L_FC,
    L_CORR, L_PREV, L_PREVV, L_PREVR, L_QMIN, L_QMAX, L_QDMAX, L_ETAJL, L_AOUT, L_BU, L_BL,
    L_TG, L_WORK, L_VACC,
    # the daqp C call: x, lam and the settings struct (float buffer); the problem and result
    # structs and the int32 sense vector (int buffer); their addresses
    L_X, L_LAM, L_SETTINGS, L_PROB, L_RES, L_SENSE, L_ADDR_PROB, L_ADDR_RES, L_ADDR_SET,
    L_ACTIVE_TOL, L_SCRATCH,
    # arms given as general chains (vfkit.chain): per arm 0 (DH table in L_DH) or 1 (packed
    # chain in L_CHAIN) in the int buffer
    L_CHAIN, L_KIND,
    # the servo model's command limits and row margins (``finish_kernel``)
    L_SERVO,
) = range(N_SLOTS)
#: rows of the kinematics scratch beyond the n_joints + 2 frames (joint and effector DQs)
WORK_EXTRA = 4
#: sizes (in 8-byte words) reserved for daqp's structs (``vfkit.daqp_abi``): the declared
#: fields, the rest zero (NULL pointers, zero counts: no hierarchy, no binaries)
DAQP_STRUCT_WORDS = abi.STRUCT_WORDS
DAQP_SETTINGS_WORDS = abi.SETTINGS_WORDS


def float_slots(n: int, m: int, na: int, njmax: int, nkrows: int, nterms: int, narows: int) -> dict[int, int]:
    """Sizes of the float buffer's parts, by slot."""
    return {
        L_DH: na * 5 * njmax, L_BASE: na * 8, L_LEN: na, L_RFP: nkrows * N_FPAR,
        L_W: m * n, L_w: m, L_V: m, L_RATE: m, L_TFP: nterms * 8, L_A: narows * n, L_B: narows,
        L_H: n * n, L_F: n, L_HC: n * n, L_FC: n, L_CORR: m, L_PREV: 2 + n, L_PREVV: m, L_PREVR: m,
        L_QMIN: n, L_QMAX: n, L_QDMAX: n, L_ETAJL: 1, L_AOUT: m * n, L_BU: n + m, L_BL: n + m,
        L_TG: na * 7, L_WORK: (njmax + WORK_EXTRA) * 8, L_VACC: n, L_SCRATCH: 2 * GEOM_ROWS + 1,
        L_X: n, L_LAM: n + m, L_SETTINGS: DAQP_SETTINGS_WORDS, L_ACTIVE_TOL: 1,
        L_CHAIN: na * (njmax + 1) * CH_WIDTH, L_SERVO: servo_size(n, m),
    }


def int_slots(na: int, nkrows: int, nterms: int, n: int = 0, m: int = 0) -> dict[int, int]:
    return {
        L_NJ: na, L_COL0: na, L_RIP: nkrows * N_IPAR, L_TIP: nterms * 4,
        L_PROB: DAQP_STRUCT_WORDS, L_RES: DAQP_STRUCT_WORDS, L_SENSE: (n + m + 1) // 2,
        L_KIND: na,
    }


def step_buffer_shape(na: int, ns: int, m: int) -> tuple[int, int]:
    """Shape of the per-step output S of ``step_entry``: one state row (``state_size``) per
    arm, then as many rows as hold the m row distances (flat from S[na, 0]). S is new
    every step, so a ControlResult keeps its distances without a copy."""
    return na + (m + ns - 1) // ns, ns
