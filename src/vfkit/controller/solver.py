"""daqp on the controller's QP: the strict solve with a workspace kept across steps, and the
relaxed solve that lets rows give way by priority when the strict QP is infeasible."""

from __future__ import annotations

import daqp
import numpy as np

from vfkit import fixedla as fla
from vfkit.controller.backends import ROW_NORM_FLOOR
from vfkit.controller.buffers import StepBuffers
from vfkit.controller.problem import Problem
from vfkit.quat import Array


class DaqpSolver:
    """``daqp.Model`` on the buffers' H, f, A, bupper, blower (reused across steps)."""

    def __init__(self, problem: Problem, buffers: StepBuffers, primal_tol: float) -> None:
        self.problem = problem
        self.b = buffers
        self.primal_tol = primal_tol
        self._sense = np.zeros(problem.n + problem.m, dtype=np.int32)
        self._zero = np.zeros(problem.n)
        self._model: daqp.Model | None = None

    def reset(self) -> None:
        """Drop the workspace (after a solver fault)."""
        self._model = None

    def solve(self) -> tuple[Array, int, Array, int]:
        """One strict solve: (x, exitflag, lam, iterations)."""
        b = self.b
        model = self._model
        if model is None:
            model = daqp.Model()
            flag, _ = model.setup(b.H, b.f, b.A, b.bupper, b.blower, self._sense)
            if flag < 0:
                return self._zero.copy(), int(flag), self._zero, 0
            settings = model.settings
            settings["primal_tol"] = self.primal_tol
            model.settings = settings
            self._model = model
        else:
            if self.problem.m:
                model.update(H=b.H, f=b.f, A=b.A, bupper=b.bupper, blower=b.blower)
            else:  # daqp 0.11 cannot update an empty A
                model.update(H=b.H, f=b.f, bupper=b.bupper, blower=b.blower)
        x, _, exitflag, info = model.solve()
        return x, int(exitflag), info["lam"], int(info.get("iterations", 0))

    def solve_relaxed(self) -> tuple[Array, int, tuple[str, ...], Array]:
        """The QP with the rows allowed to give way, when the strict one is infeasible.

        Each row k gets a slack s_k >= 0: W_k q_dot - s_k <= w_k, priced at
        10^priority s_k + 1e-3 s_k^2 / 2 (exact penalty: a row gives way only when nothing
        cheaper can). A boundary row may give way only down to "its excess does not grow"
        (W_k q_dot <= -rate_k, i.e. s_k <= max(0, -rate_k - w_k)): a violated boundary is
        returned to more slowly, never left further; a satisfied one is not relaxed at
        all. A rate-limit row (the entry-point speed) may give way entirely. Joint position
        and velocity limits stay hard. Returns (q_dot, exitflag, relaxed labels, lam).
        """
        p, b = self.problem, self.b
        n, m = p.n, p.m
        A = b.A
        bu_rows = b.bupper[n:]
        norms = np.maximum(np.sqrt((b.W * b.W).sum(axis=1)), ROW_NORM_FLOOR)
        # W_k q_dot - s_k <= w_corr_k (this step's w with the discrete-time correction c_k =
        # w_k - w_corr_k >= 0) and s_k <= -rate_k - w_k give W_k q_dot <= -rate_k - c_k: the
        # excess does not grow over the step, its one-step linearisation error included
        # (bounded by -rate_k alone, a boundary sliding at u left by about (u dt)^2 a step)
        lim = -b.rate - b.w
        sv = b.servo
        if sv[0] != 0.0:  # servo mode: the row's servo margin (kernel.finish_kernel) may give way too
            lim = lim + sv[1 + 2 * n : 1 + 2 * n + m] * fla.matvec(np.abs(b.W), sv[1 + n : 1 + 2 * n])
        smax = np.where(p.boundary, np.maximum(0.0, lim) / norms, 1e30)
        idx = np.flatnonzero(smax > 0.0)
        r = idx.size
        if r == 0:
            return self._zero.copy(), -1, (), np.zeros(n + m)
        H2 = np.zeros((n + r, n + r))
        H2[:n, :n] = b.H
        H2[n:, n:] = 1e-3 * np.eye(r)
        f2 = np.concatenate((b.f, p.relax_price[idx]))
        A2 = np.zeros((m, n + r))
        A2[:, :n] = A
        A2[idx, n + np.arange(r)] = -1.0
        bu2 = np.concatenate((b.bupper[:n], smax[idx], bu_rows))
        bl2 = np.concatenate((b.blower[:n], np.zeros(r), np.full(m, -1e30)))
        x, _, exitflag, info = daqp.solve(
            H2, f2, A2, bu2, bl2, np.zeros(n + r + m, dtype=np.int32), primal_tol=self.primal_tol
        )
        if exitflag not in (1, 2):
            return self._zero.copy(), int(exitflag), (), np.zeros(n + m)
        x = np.asarray(x, dtype=float)
        s = x[n:]
        gave = tuple(p.labels[int(k)] for k, sk in zip(idx, s) if sk > 1e-9)
        lam = info["lam"]
        lam_std = np.concatenate((lam[:n], lam[n + r :]))
        return x[:n].copy(), int(exitflag), gave, lam_std
