"""Base classes of the linear constraints ``W q_dot <= w`` of the control QP.

A ``RowConstraint`` owns a fixed number of rows over ALL joints of all arms, with stable
labels. ``VFIConstraint`` is the vector-field inequality of docs/vfi.md section 3: a
subclass supplies only the geometry (distance, Jacobian blocks, residual); the base class
turns it into a row for a safe zone (stay inside) or a restricted zone (stay outside).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from enum import Enum
from typing import Any, NamedTuple

import numpy as np

from vfkit import fixedla as fla
from vfkit.errors import ConfigError
from vfkit.kernel import KernelRow
from vfkit.layout import GEOM_ROWS, K_ROWS, arm_block, arm_geom_block
from vfkit.quat import Array
from vfkit.robots import RobotState
from vfkit.rowtypes import register_row_type


class Zone(Enum):
    SAFE = "safe"  # D <= D_safe: stay inside
    RESTRICTED = "restricted"  # D >= D_safe: stay outside

    @classmethod
    def parse(cls, value: Any, field: str = "zone") -> Zone:
        """A Zone from itself or its name ("safe" / "restricted"), else ConfigError."""
        if isinstance(value, cls):
            return value
        if isinstance(value, str) and value.lower() in ("safe", "restricted"):
            return cls(value.lower())
        raise ConfigError(field, value, '"safe" (stay inside the boundary) or "restricted" (stay outside)')


#: the priorities a constraint may have (``RowConstraint.priority``; higher wins)
PRIORITIES = range(0, 7)


def check_priority(value: Any, field: str) -> int:
    """``value`` if it is one of ``PRIORITIES`` (an int, not a bool), else
    ``ConfigError(field, ...)``: the one check of a priority (constructors and ``Problem``)."""
    if isinstance(value, bool) or not isinstance(value, int) or value not in PRIORITIES:
        raise ConfigError(
            field, value, f"an integer from {PRIORITIES[0]} to {PRIORITIES[-1]} (higher wins)"
        )
    return value


#: a row's (distance_m, bound_m, slack_m), see RowConstraint.row_diagnostics
RowReport = tuple[float, float, float]
_NO_REPORT: RowReport = (math.nan, math.nan, math.nan)


class RowConstraint(ABC):
    """A block of rows of ``W q_dot <= w``; row k always means the same thing.

    The one row contract: ``fill_rows`` writes the block's rows as coefficients over each
    arm's K = [J_t; J_l; J_m; J_r] (``vfkit.layout``) into preallocated arrays, so that
    W = C blockdiag(K_1, K_2, ...). A block whose math the compiled kernel knows also
    describes itself with ``kernel_rows`` (then ``fill_rows`` is its reference form).
    """

    name: str
    #: rank in the priority order when rows conflict (higher wins; joint limits are above
    #: every row and never relaxed): shaft-shaft 4 > entry spheres 3 > LVF (and other
    #: boundaries) 2 > entry-point speed 1. See ``Controller`` and docs/controller.md.
    priority: int = 2

    @property
    @abstractmethod
    def labels(self) -> tuple[str, ...]:
        """One stable label per row."""

    @property
    def boundaries(self) -> tuple[bool, ...]:
        """Per row: True when the row guards a boundary (its v is a signed excess); such a
        row may be relaxed only down to "v does not grow". False for rate limits, which
        may give way entirely (at their priority's price)."""
        return (True,) * len(self.labels)

    @abstractmethod
    def fill_rows(
        self, states: Sequence[RobotState], t: float, C: Array, w: Array, v: Array, rate: Array
    ) -> None:
        """Write this block's k rows: C (k x K_ROWS * n_arms, zeroed by the caller) with
        the row's sign included, w (k,), the signed excess v over the boundary (<= 0 is
        allowed; 0 for rows without a boundary) and rate, what moving primitives add to
        dv/dt (dv/dt = W q_dot + rate)."""

    @property
    def corrections(self) -> tuple[bool, ...]:
        """Per row: feed the measured one-step linearisation error forward (Controller)."""
        return (False,) * len(self.labels)

    def kernel_rows(self) -> list[Any] | None:
        """This block as ``vfkit.kernel.KernelRow`` s, or None (the Python fallback)."""
        return None

    def rows(self, states: Sequence[RobotState], t: float) -> tuple[Array, Array]:
        """(W, w) of this block over all joints of all arms (for tests and inspection)."""
        na = len(states)
        k = len(self.labels)
        C = np.zeros((k, K_ROWS * na))
        w = np.zeros(k)
        self.fill_rows(states, t, C, w, np.zeros(k), np.zeros(k))
        return fla.matmul(C, stacked_K(states)), w

    def violation(self, states: Sequence[RobotState], t: float) -> float:
        """How far a geometric boundary is crossed (m); 0 for blocks without one (rate limits)."""
        return 0.0

    def row_diagnostics(self, states: Sequence[RobotState], t: float) -> tuple[RowReport, ...]:
        """Per row (distance_m, bound_m, slack_m) at ``states``, t (``ControlResult.diagnostics``);
        NaN for rows that are not distances (rate limits)."""
        return (_NO_REPORT,) * len(self.labels)

    def diagnostics_from_distances(self, D: Sequence[float], t: float) -> tuple[RowReport, ...]:
        """``row_diagnostics`` from the distances the compiled kernel wrote for this block's
        rows (the D of its ``kernel_rows``, in their order)."""
        return (_NO_REPORT,) * len(self.labels)

    @classmethod
    def example(cls, workspace: Any) -> RowConstraint:
        """An instance in ``workspace`` for the registry's tests (see register_constraint)."""
        raise NotImplementedError(f"{cls.__name__} gives no example")


def stacked_K(states: Sequence[RobotState]) -> Array:
    """blockdiag(K_1, K_2, ...): (K_ROWS * n_arms) x n_joints."""
    n = sum(s.n for s in states)
    out = np.zeros((K_ROWS * len(states), n))
    j = 0
    for i, s in enumerate(states):
        out[arm_block(i), j : j + s.n] = s.K
        j += s.n
    return out


Blocks = tuple[tuple[int, Array], ...]
#: (arm, GEOM_ROWS coefficients c) with J_block = c . [J_t; J_l; J_m] of that arm
CoeffBlocks = tuple[tuple[int, tuple[float, ...]], ...]


#: every constraint type by name (``register_constraint``); the tests iterate it, so a type
#: registered here, a user's included, is finite-difference checked without a list to keep
CONSTRAINT_TYPES: dict[str, type[RowConstraint]] = {}


def register_constraint(name: str, *, geometry: Any = None, params: Sequence[Any] = ()) -> Any:
    """Class decorator: register a constraint type under ``name``. The class must give
    ``example(workspace)``, an instance the registry's tests can check.

    With ``geometry`` (a numba function) and ``params`` (its schema, ``vfkit.rowtypes.Param``
    s) it also registers a compiled row type of the same name (``vfkit.rowtypes.base``) as
    ``cls.row_type``: a ``CompiledConstraint`` then names it in ``kernel_spec`` and runs in
    the compiled step. A schema that does not match the function is a ``ConfigError`` here,
    naming the parameter."""

    def deco(cls: type[RowConstraint]) -> type[RowConstraint]:
        if not isinstance(name, str) or not name:
            raise ConfigError("constraint type name", name, "a non-empty string")
        if name in CONSTRAINT_TYPES and CONSTRAINT_TYPES[name] is not cls:
            raise ConfigError(
                "constraint type name", name, f"a name not taken (by {CONSTRAINT_TYPES[name].__name__})"
            )
        if getattr(cls.example, "__func__", None) is RowConstraint.example.__func__:  # type: ignore[attr-defined]
            raise ConfigError(f"{cls.__name__}.example", None, "a classmethod example(workspace) -> instance")
        if geometry is not None:
            cls.row_type = register_row_type(name, geometry, params, doc=cls.__doc__ or "")  # type: ignore[attr-defined]
        cls.type_name = name  # type: ignore[attr-defined]
        CONSTRAINT_TYPES[name] = cls
        return cls

    return deco


class VFIConstraint(RowConstraint):
    """One vector-field inequality row ([VFI] Eqs. 13-14; docs/vfi.md section 3).

    Restricted zone (D >= D_safe):  -J q_dot <= eta (D - D_safe) + zeta_safe
    Safe zone       (D <= D_safe):   J q_dot <= eta (D_safe - D) - zeta_safe
    with zeta_safe = zeta - dD_safe/dt. With ``use_residual=False`` the residual and the
    boundary's own rate are dropped (the Kapoor-style constraint, for the comparison).

    ``bound_m`` is the boundary as a distance in metres (for squared distances
    D_safe = bound_m^2). ``margin_m`` moves the boundary into the allowed region by that
    much, a deliberate allowance for the 1 ms Euler step (docs/controller.md, discrete time).
    ``slack`` (units of D per second) is added to w: 1e-9 lets two opposite rows that
    leave a single allowed value stay consistent.
    """

    squared: bool = True

    def __init__(
        self,
        *,
        name: str,
        zone: Zone,
        eta: float,
        bound_m: float,
        use_residual: bool = True,
        margin_m: float = 0.0,
        slack: float = 0.0,
    ) -> None:
        if not (np.isfinite(eta) and eta >= 0):
            raise ConfigError(f"{name}.eta", eta, "a finite gain >= 0 (1/s)")
        if not np.isfinite(bound_m) or (self.squared and bound_m <= 0):
            raise ConfigError(
                f"{name}.bound_m", bound_m, "a finite distance (> 0 m for a squared distance)"
            )
        if not (np.isfinite(margin_m) and margin_m >= 0):
            raise ConfigError(f"{name}.margin_m", margin_m, "a finite margin >= 0 m")
        self.name = name
        self.zone = zone
        self.eta = float(eta)
        self.bound_m = float(bound_m)
        self.use_residual = use_residual
        self.margin_m = float(margin_m)
        self.slack = float(slack)
        self._restricted = zone is Zone.RESTRICTED
        #: feed the previous step's measured linearisation error forward (Controller.step);
        #: on for squared distances, where sliding along the boundary costs D a second-order
        #: (v dt)^2 per step that the first-order row cannot see (docs/controller.md, discrete time)
        self.discrete_correction = self.squared and use_residual
        # a boundary that does not move is turned into D_safe once, not every step
        self._static_safe = (
            self.safe_distance(0.0) if type(self).boundary is VFIConstraint.boundary else None
        )

    @property
    def labels(self) -> tuple[str, ...]:
        return (self.name,)

    @abstractmethod
    def coefficients(self, states: Sequence[RobotState], t: float) -> tuple[float, CoeffBlocks, float]:
        """(D, ((arm, c), ...), zeta) at time t; J_block = c . [J_t; J_l; J_m] (the geometry)."""

    def distance(self, states: Sequence[RobotState], t: float) -> tuple[float, Blocks, float]:
        """(D, ((arm, J_block), ...), zeta) at time t."""
        D, cblocks, zeta = self.coefficients(states, t)
        return D, tuple((arm, fla.vecmat(c, states[arm].K[:GEOM_ROWS])) for arm, c in cblocks), zeta

    @property
    def sign(self) -> float:
        """+1 for a safe zone (J q_dot <= ...), -1 for a restricted zone (-J q_dot <= ...)."""
        return 1.0 if self.zone is Zone.SAFE else -1.0

    def row(self, states: Sequence[RobotState], t: float) -> tuple[CoeffBlocks, float, float, float]:
        """The row as (unsigned coefficient blocks, w, v, rate); the row itself is sign * J.

        v = sign (D - D_safe) is the signed excess over the boundary (<= 0 allowed) and
        rate = sign zeta_safe what the moving primitives add to dv/dt, so that
        dv/dt = sign J q_dot + rate and w = -eta v - rate + slack.
        """
        D, cblocks, zeta = self.coefficients(states, t)
        static = self._static_safe
        D_safe, D_safe_dot = self.safe_distance(t) if static is None else static
        zeta_safe = (zeta - D_safe_dot) if self.use_residual else 0.0
        if self._restricted:
            v = D_safe - D
            return cblocks, self.eta * (D - D_safe) + zeta_safe + self.slack, v, -zeta_safe
        return cblocks, self.eta * (D_safe - D) - zeta_safe + self.slack, D - D_safe, zeta_safe

    def boundary(self, t: float) -> tuple[float, float]:
        """(bound in metres, its rate in m/s) at time t; override for a moving boundary."""
        return self.bound_m, 0.0

    def safe_distance(self, t: float) -> tuple[float, float]:
        """(D_safe, dD_safe/dt), the margin applied on the allowed side."""
        b, b_dot = self.boundary(t)
        b = b + self.margin_m if self.zone is Zone.RESTRICTED else b - self.margin_m
        if self.squared:
            return b * b, 2.0 * b * b_dot
        return b, b_dot

    def violation(self, states: Sequence[RobotState], t: float) -> float:
        """How far the true boundary (no margin) is crossed, in metres (0 when allowed)."""
        D, _, _ = self.coefficients(states, t)
        b, _ = self.boundary(t)
        dist = float(np.sqrt(max(D, 0.0))) if self.squared else D
        return max(0.0, b - dist) if self.zone is Zone.RESTRICTED else max(0.0, dist - b)

    def report(self, D: float, t: float) -> RowReport:
        """(distance_m, bound_m, slack_m) for the distance D at time t: the distance in metres
        (sqrt of a squared D), the true boundary (no margin) and the signed room to it
        (> 0 allowed side, < 0 crossed; -slack_m is ``violation`` when crossed)."""
        dist = math.sqrt(max(D, 0.0)) if self.squared else float(D)
        b = self.boundary(t)[0]
        return dist, b, (dist - b) if self._restricted else (b - dist)

    def row_diagnostics(self, states: Sequence[RobotState], t: float) -> tuple[RowReport, ...]:
        return (self.report(self.coefficients(states, t)[0], t),)

    def diagnostics_from_distances(self, D: Sequence[float], t: float) -> tuple[RowReport, ...]:
        return (self.report(D[0], t),)

    @property
    def corrections(self) -> tuple[bool, ...]:
        return (self.discrete_correction,)

    def fill_rows(
        self, states: Sequence[RobotState], t: float, C: Array, w: Array, v: Array, rate: Array
    ) -> None:
        cblocks, w[0], v[0], rate[0] = self.row(states, t)
        sign = self.sign
        row = C[0]
        for arm, c in cblocks:
            row[arm_geom_block(arm)] = [sign * x for x in c]

    def kernel_spec(self) -> KernelSpec | None:
        """This distance as a compiled row type (``KernelSpec``), or None for a type the
        kernel does not know (it then runs in Python). See ``CompiledConstraint``."""
        return None

    def __getstate__(self) -> dict[str, Any]:
        """Pickled or copied without the packed spec (it holds compiled functions)."""
        state = dict(self.__dict__)
        state.pop("_packed", None)
        return state

    def _packed_spec(self) -> tuple[Any, tuple[int, ...], tuple[float, ...], int] | None:
        """(row type, arms, packed float params, flag) of ``kernel_spec``, packed once."""
        cached = self.__dict__.get("_packed")
        if cached is None:
            spec = self.kernel_spec()
            if spec is None:
                return None
            rt = spec.row_type
            cached = (rt, tuple(spec.arms), rt.pack(spec.params, self.name), int(spec.flag))
            self.__dict__["_packed"] = cached
        return cached  # type: ignore[no-any-return]

    def kernel_rows(self) -> list[Any] | None:
        spec = self._packed_spec()
        if spec is None or self._static_safe is None:
            return None
        rt, arms, params, flag = spec
        d_safe, d_safe_dot = self._static_safe
        return [
            KernelRow(
                rt.code, arms, self._restricted, self.use_residual, self.discrete_correction,
                self.eta, d_safe, d_safe_dot, self.slack, self.sign, params, flag,
            )
        ]


class KernelSpec(NamedTuple):
    """A distance as a compiled row type: the ``vfkit.rowtypes`` type, the arms (one, or
    two: the second is the type's arm b), its float parameters by name (the type's schema)
    and its integer flag (a variant of the type, e.g. 1: the second primitive is arm b's)."""

    row_type: Any
    arms: tuple[int, ...]
    params: Mapping[str, Any]
    flag: int = 0


class CompiledConstraint(VFIConstraint):
    """A ``VFIConstraint`` whose distance is a compiled row type: give ``kernel_spec()``
    and nothing else. ``coefficients`` (the reference path, the diagnostics, the tests) is
    the row type's own geometry run as Python (``RowType.evaluate``), so the compiled and
    the reference rows come from one text. The spec is packed once, at first use: the
    parameters are fixed after construction."""

    def coefficients(self, states: Sequence[RobotState], t: float) -> tuple[float, CoeffBlocks, float]:
        spec = self._packed_spec()
        if spec is None:
            raise NotImplementedError(f"{type(self).__name__}: neither kernel_spec() nor coefficients()")
        rt, arms, p, flag = spec
        a = arms[0]
        sa = states[a]
        ga = _flat_geom(sa)
        if len(arms) == 1:
            D, ca, _, zeta = rt.evaluate(ga, ga, sa.length_m, sa.length_m, p, flag, t)
            return D, ((a, ca),), zeta
        b = arms[1]
        sb = states[b]
        D, ca, cb, zeta = rt.evaluate(ga, _flat_geom(sb), sa.length_m, sb.length_m, p, flag, t)
        return D, ((a, ca), (b, cb)), zeta


def _flat_geom(state: RobotState) -> tuple[float, ...]:
    """An arm's geometry vector (t, l, m, s: ``vfkit.geometry.G_*``) from its state."""
    g = state.geom
    return g[0] + g[1] + g[2] + g[3]  # type: ignore[no-any-return]
