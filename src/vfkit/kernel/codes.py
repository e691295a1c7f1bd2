"""The step codes of the compiled step (numba: compiled constants): what
``step_solve_entry`` returns first, and what ``step_entry`` and ``accept_kernel`` return,
so the numbers mean one thing in the kernel and in ``vfkit.controller.result``.

``StepCode`` names them for Python; the compiled functions return the plain ints below
(numba would box an enum member into a Python object at every call's return).
"""

from __future__ import annotations

from enum import IntEnum


class StepCode(IntEnum):
    """The first value the compiled step returns (``kernel.step_solve_entry``); ``step_entry``
    returns ``OPTIMAL``, ``BAD_INPUT`` or ``BUFFER_TOO_SMALL``, ``accept_kernel`` ``OPTIMAL``,
    ``NON_FINITE_SOLUTION`` or ``OVER_VELOCITY_LIMITS``."""

    OPTIMAL = 0
    BAD_INPUT = 1
    """A non-finite q, t or target (``Controller.validate_inputs`` names it)."""
    NOT_OPTIMAL = 2
    """daqp's exitflag is not 1 or 2 (the exitflag, -1 infeasible, says why)."""
    NON_FINITE_SOLUTION = 3
    OVER_VELOCITY_LIMITS = 4
    BUFFER_TOO_SMALL = 5
    """The state buffer S is smaller than ``kernel.step_buffer_shape``."""


#: the codes as the compiled functions return them (plain ints)
OPTIMAL = int(StepCode.OPTIMAL)
BAD_INPUT = int(StepCode.BAD_INPUT)
NOT_OPTIMAL = int(StepCode.NOT_OPTIMAL)
NON_FINITE_SOLUTION = int(StepCode.NON_FINITE_SOLUTION)
OVER_VELOCITY_LIMITS = int(StepCode.OVER_VELOCITY_LIMITS)
BUFFER_TOO_SMALL = int(StepCode.BUFFER_TOO_SMALL)
