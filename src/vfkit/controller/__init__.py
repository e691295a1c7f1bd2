"""The control QP over both arms: assembly (``build``) and solution (``step``) with daqp.

min_{q_dot} 1/2 q_dot^T H q_dot + f^T q_dot  s.t.  W q_dot <= w,  lb <= q_dot <= ub.

Where each part lives:

- ``problem``: the problem as one table (``Problem``: rows, terms, labels, priorities) and
  the rows and terms computed in Python (``PythonRows``);
- ``backends``: the two backends behind one interface, ``"compiled"`` (the default: one
  numba call per step for kinematics, rows and objective, ``vfkit.kernel``) and
  ``"reference"`` (dqrobotics' ``Robot.state`` and each constraint's ``fill_rows``: the
  oracle the compiled one is tested against, docs/controller.md);
- ``buffers``: the named work arrays both write (``StepBuffers``);
- ``solver``: daqp, strict and relaxed (``DaqpSolver``);
- ``result``: ``ControlResult``, ``StepCode`` and the one mapping from a step's code and
  daqp's exitflag to a status and message (``stop_reason``);
- ``controller``: ``Controller``, which runs a step on either backend the same way.

Rows are normalised to unit norm before solving (zero rows guarded) and daqp runs with
``primal_tol = 1e-10``: its default absolute tolerance (1e-6) would accept violations of
squared-distance rows whose norms are about 1e-3 (docs/controller.md, discrete time).
"""

from vfkit.controller.controller import (  # the package's names, handed on
    BACKENDS,
    INFEASIBLE,
    LIMIT_VIOLATION,
    OPTIMAL,
    PRIMAL_TOL,
    QP,
    SOLVER_ERROR,
    Backend,
    CompiledBackend,
    Controller,
    ControlResult,
    DaqpSolver,
    KernelState,
    Problem,
    PythonRows,
    ReferenceBackend,
    RowDiagnostic,
    RowTable,
    StepBuffers,
    StepCode,
    excess_growth_tolerance,
    stop_reason,
)

__all__ = [
    "BACKENDS",
    "INFEASIBLE",
    "LIMIT_VIOLATION",
    "OPTIMAL",
    "PRIMAL_TOL",
    "QP",
    "SOLVER_ERROR",
    "Backend",
    "CompiledBackend",
    "ControlResult",
    "Controller",
    "DaqpSolver",
    "KernelState",
    "Problem",
    "PythonRows",
    "ReferenceBackend",
    "RowDiagnostic",
    "RowTable",
    "StepBuffers",
    "StepCode",
    "excess_growth_tolerance",
    "stop_reason",
]
