"""Generic VFI primitive pairs: one registered type per pair of [VFI] primitives.

Each type couples a primitive of one arm (``arm``): its tooltip point t, its shaft line
(l, m = t x l) or its shaft segment [t - L l, t], with either a workspace primitive (a
point, a line or a plane) that is fixed or moves with time, or a primitive of the other
arm (``other_arm``). ``zone="safe"`` keeps the distance at most the bound (stay inside),
``zone="restricted"`` at least the bound (stay outside) (docs/vfi.md section 3).

A moving workspace primitive is translated by o(t) = v t + A u sin(2 pi f t)
(``velocity_m_s`` v, ``amplitude_m`` A along the unit ``direction`` u, ``frequency_hz`` f;
``Motion``); its residual zeta, the distance's time derivative due to that motion, enters
the row, so the fixture is tracked, not lagged ([VFI] Eqs. 13-14). Pairs of two arms have
no residual: both primitives are driven by the QP.

Each class checks its parameters and names its compiled row type (``kernel_spec``: a
module of ``vfkit.rowtypes``, which holds the distance, the Jacobian blocks and the
residual once, for the kernel and for the reference path alike); the formulas are in
docs/vfi.md sections 2 and 5. The paper's fixtures are thin subclasses:
``EntrySphere`` is a safe ``LinePoint`` at the incision point, ``LVFCylinder`` a safe
``LinePoint`` from R1's shaft to R2's tooltip, ``LVFPlane`` a ``PlanePoint`` from R1's
tooltip plane to R2's tooltip, ``ShaftShaft`` a restricted ``SegmentSegment`` and
``TooltipPlane`` a ``PointPlane``.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit.constraints.base import CompiledConstraint, KernelSpec, Zone, check_priority, register_constraint
from vfkit.errors import ConfigError
from vfkit.geometry import motion as _motion_c
from vfkit.geometry import plane_offset as _plane_offset_c
from vfkit.geometry import python_twin
from vfkit.rowtypes import (
    line_line,
    line_point,
    plane_point,
    point_line,
    point_plane,
    point_point,
    segment_segment,
)

Vec3 = tuple[float, float, float]
_ZERO: Vec3 = (0.0, 0.0, 0.0)
_ZERO7 = (0.0,) * 7
#: the parameters of a row whose second primitive is the other arm's (the type reads none)
_NO_POINT = {"point": _ZERO, "motion": _ZERO7}
_NO_LINE = {"point": _ZERO, "axis": _ZERO, "motion": _ZERO7}
_motion = python_twin(_motion_c)
_plane_offset = python_twin(_plane_offset_c)
_ROBOT_NAMES = {"R1": 0, "R2": 1}


# -- parameter checks --------------------------------------------------------------------------
def _vec3(value: Any, field: str, *, unit: bool = False) -> Vec3:
    """Three finite floats (normalised with ``unit``, which refuses a zero vector)."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.shape != (3,) or not np.isfinite(a).all():
        raise ConfigError(field, _plain(value), "a finite 3-vector")
    if unit:
        n = fla.norm(a)
        if n < 1e-9:
            raise ConfigError(field, a.tolist(), "a nonzero 3-vector (it is normalised)")
        a = a / n
    x, y, z = a.tolist()
    return x, y, z


def _plain(value: Any) -> Any:
    return value.tolist() if isinstance(value, np.ndarray) else value


def arm_index(value: Any, field: str) -> int:
    """A 0-based arm index from an int or a robot name "R1" / "R2"."""
    if isinstance(value, str) and value in _ROBOT_NAMES:
        return _ROBOT_NAMES[value]
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= 0:
        return int(value)
    raise ConfigError(field, value, 'an arm index (0-based int) or a robot name "R1" / "R2"')


def finite_value(value: Any, field: str, what: str, *, minimum: float | None = None) -> float:
    """``value`` as a float; ``ConfigError(field, value, what)`` for a bool, a non-number,
    NaN, inf or a value under ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ConfigError(field, value, what)
    v = float(value)
    if not math.isfinite(v) or (minimum is not None and v < minimum):
        raise ConfigError(field, value, what)
    return v


@dataclass(frozen=True)
class Motion:
    """The translation of a workspace primitive: o(t) = v t + A u sin(2 pi f t).

    ``velocity_m_s`` v (m/s), ``amplitude_m`` A (m) along the unit ``direction`` u,
    ``frequency_hz`` f (Hz). ``Motion()`` is a fixed primitive. A point p0 moves to
    p0 + o(t), a line keeps its axis and passes through p0 + o(t), a plane <x, n> = d0
    keeps its normal and becomes <x - o(t), n> = d0.
    """

    velocity_m_s: Vec3 = _ZERO
    amplitude_m: float = 0.0
    frequency_hz: float = 0.0
    direction: Vec3 = _ZERO

    @classmethod
    def build(
        cls, name: str, velocity_m_s: Any, amplitude_m: Any, frequency_hz: Any, direction: Any,
        default_direction: Vec3 | None = None,
    ) -> Motion:
        """A checked Motion from constructor parameters (``direction`` may default to a
        plane's normal; it is needed only with an amplitude)."""
        v = _ZERO if velocity_m_s is None else _vec3(velocity_m_s, f"{name}.velocity_m_s")
        amp = finite_value(amplitude_m, f"{name}.amplitude_m", "a finite amplitude >= 0 m", minimum=0.0)
        freq = finite_value(frequency_hz, f"{name}.frequency_hz", "a finite frequency >= 0 Hz", minimum=0.0)
        if direction is not None:
            u = _vec3(direction, f"{name}.direction", unit=True)
        elif amp != 0.0:
            if default_direction is None:
                raise ConfigError(
                    f"{name}.direction", None, "a nonzero 3-vector (the oscillation's direction)"
                )
            u = default_direction
        else:
            u = _ZERO
        return cls(v, amp, freq, u)

    @property
    def moving(self) -> bool:
        return self.velocity_m_s != _ZERO or (self.amplitude_m != 0.0 and self.direction != _ZERO)

    @property
    def params(self) -> tuple[float, ...]:
        """The 7 motion params of the row types: v, A u, f (``vfkit.geometry.motion``)."""
        a = self.amplitude_m
        ux, uy, uz = self.direction
        return (*self.velocity_m_s, a * ux, a * uy, a * uz, self.frequency_hz)

    def __call__(self, t: float) -> tuple[Vec3, Vec3]:
        """(o(t), do/dt), evaluated as the kernel does (``vfkit.geometry.motion``)."""
        ox, oy, oz, vx, vy, vz = _motion(self.params, 0, t)
        return (ox, oy, oz), (vx, vy, vz)


#: a pair type's keyword without a default
REQUIRED = inspect.Parameter.empty
#: a keyword of a pair type's constructor: its name, default (or ``REQUIRED``) and annotation
Keyword = tuple[str, Any, str]
#: the keywords every pair type takes after its own: the gains, the motion of its workspace
#: primitive (``_MOTION``, for a type whose primitive may move) and the row's flags
_GAINS: tuple[Keyword, ...] = (("eta", 10.0, "float"), ("margin_m", 1e-5, "float"))
_MOTION: tuple[Keyword, ...] = (
    ("velocity_m_s", None, "Any"), ("amplitude_m", 0.0, "float"), ("frequency_hz", 0.0, "float"),
    ("direction", None, "Any"),
)
_FLAGS: tuple[Keyword, ...] = (
    ("use_residual", True, "bool"), ("priority", 2, "int"), ("name", None, "str | None"),
)


def pair_keywords(*own: str | tuple[str, Any], moving: bool = True) -> tuple[Keyword, ...]:
    """A pair type's constructor keywords, in order: its ``own`` (a name: required; or
    (name, default); a length ``*_m`` is a float, anything else ``Any``), then eta, margin_m,
    the motion's four (``moving``), use_residual, priority and name (``_GAINS``, ``_MOTION``,
    ``_FLAGS``)."""
    head = []
    for k in own:
        name, default = (k, REQUIRED) if isinstance(k, str) else k
        head.append((name, default, "float" if name.endswith("_m") else "Any"))
    return (*head, *_GAINS, *(_MOTION if moving else ()), *_FLAGS)


def _pair_init(cls: type, keywords: tuple[Keyword, ...]) -> Any:
    """The ``__init__`` of a pair type from its keywords, keyword-only, as it would be written
    out by hand (a missing or unknown keyword is Python's own TypeError; ``inspect.signature``
    gives the keywords, annotations and defaults): it hands them, by name, to ``_build``."""
    params = ", ".join(
        f"{k}: {a!r}" if d is REQUIRED else f"{k}: {a!r} = _d_{k}" for k, d, a in keywords
    )
    values = ", ".join(f"{k!r}: {k}" for k, _, _ in keywords)
    src = f"def __init__(self, *, {params}) -> 'None':\n    self._build({{{values}}})\n"
    ns: dict[str, Any] = {f"_d_{k}": d for k, d, _ in keywords if d is not REQUIRED}
    code = compile(src, f"<{cls.__name__}.__init__: vfkit.constraints.pairs>", "exec", dont_inherit=True)
    exec(code, ns)  # noqa: S102 - the text above, from the class's own table
    init = ns["__init__"]
    init.__qualname__ = f"{cls.__name__}.__init__"
    init.__module__ = cls.__module__
    return init


class _Pair(CompiledConstraint):
    """What every pair shares: the arm(s), zone, gains, the name and a moving primitive.

    A pair type declares its constructor as data, ``keywords`` (``pair_keywords``), and its
    one ``__init__`` is made from it; ``_build`` then checks and keeps the values: the second
    primitive (``_primitive``), the bound (``_bound``) and the rest (``_setup``)."""

    arm: int
    other_arm: int | None
    motion: Motion
    #: the constructor's keywords (``pair_keywords``); a type that declares them gets its
    #: ``__init__`` from them
    keywords: tuple[Keyword, ...] = ()
    #: the keyword that is the row's bound (m)
    bound_keyword = "radius_m"
    #: the second primitive is a workspace line (``point`` and ``axis``) or the other arm's
    with_axis = False

    def __init__(self, **kwargs: Any) -> None:
        """Each pair type's own, made from its ``keywords`` (``__init_subclass__``)."""
        raise TypeError(f"{type(self).__name__} declares no keywords")  # pragma: no cover

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "keywords" in cls.__dict__:
            cls.__init__ = _pair_init(cls, cls.keywords)  # type: ignore[method-assign]

    def _build(self, v: dict[str, Any]) -> None:
        motion = self._primitive(v)
        self._setup(
            arm=v["arm"], other_arm=v.get("other_arm"), zone=v["zone"], eta=v["eta"], bound_m=self._bound(v),
            margin_m=v["margin_m"], use_residual=v["use_residual"], priority=v["priority"], name=v["name"],
            motion=motion,
        )

    def _primitive(self, v: dict[str, Any]) -> Motion | None:
        """Check and keep the second primitive; its motion (a workspace point or line that
        may move, or ``other_arm``'s)."""
        return self._workspace_primitive(
            v["point"], v["other_arm"], v["velocity_m_s"], v["amplitude_m"], v["frequency_hz"],
            v["direction"], axis=v.get("axis"), with_axis=self.with_axis,
        )

    def _bound(self, v: dict[str, Any]) -> float:
        """The row's bound (m), checked by ``_setup`` for a squared distance."""
        return v[self.bound_keyword]  # type: ignore[no-any-return]

    def _setup(
        self, *, arm: Any, other_arm: Any, zone: Any, eta: float, bound_m: float, margin_m: float,
        use_residual: bool, priority: Any, name: str | None, motion: Motion | None,
    ) -> None:
        kind = type(self).type_name  # type: ignore[attr-defined]
        a = arm_index(arm, f"{kind}.arm")
        b = None if other_arm is None else arm_index(other_arm, f"{kind}.other_arm")
        if b is not None and b == a:
            raise ConfigError(f"{kind}.other_arm", other_arm, f"an arm other than arm ({a})")
        z = Zone.parse(zone, f"{kind}.zone")
        if self.squared:
            finite_value(bound_m, f"{kind}.radius_m", "a finite distance > 0 m", minimum=0.0)
            if bound_m <= 0.0:
                raise ConfigError(f"{kind}.radius_m", bound_m, "a finite distance > 0 m")
        finite_value(eta, f"{kind}.eta", "a finite gain >= 0 (1/s)", minimum=0.0)
        finite_value(margin_m, f"{kind}.margin_m", "a finite margin >= 0 m", minimum=0.0)
        check_priority(priority, f"{kind}.priority")
        if name is not None and (not isinstance(name, str) or not name):
            raise ConfigError(f"{kind}.name", name, "a non-empty row label")
        pair = f".R{b + 1}" if b is not None else ""
        super().__init__(
            name=name or f"{kind}.R{a + 1}{pair}.{z.value}", zone=z, eta=eta, bound_m=bound_m,
            use_residual=use_residual, margin_m=margin_m,
        )
        self.arm = a
        self.other_arm = b
        self.priority = priority
        self.motion = motion if motion is not None else Motion()

    def _workspace_or_arm(self, point: Any, other_arm: Any, what: str) -> None:
        """Exactly one of a workspace primitive and ``other_arm``."""
        kind = type(self).type_name  # type: ignore[attr-defined]
        if (point is None) == (other_arm is None):
            raise ConfigError(
                f"{kind}.{what}", _plain(point),
                f"exactly one of {what} (a workspace primitive) and other_arm (the other arm's)",
            )

    @staticmethod
    def _no_motion_with_arm(kind: str, other_arm: Any, velocity_m_s: Any, amplitude_m: Any) -> None:
        if other_arm is not None and (velocity_m_s is not None or amplitude_m not in (0, 0.0)):
            raise ConfigError(
                f"{kind}.other_arm", other_arm, "no velocity_m_s / amplitude_m with other_arm "
                "(a primitive of an arm moves with the arm)"
            )

    def _workspace_primitive(
        self, point: Any, other_arm: Any, velocity_m_s: Any, amplitude_m: float, frequency_hz: float,
        direction: Any, *, axis: Any = None, with_axis: bool = False,
    ) -> Motion:
        """Check and keep the second primitive: a workspace ``point`` (and, ``with_axis``, the
        line's ``axis``) that may move, or ``other_arm``'s (which moves with that arm).
        Returns the primitive's motion."""
        kind = type(self).type_name  # type: ignore[attr-defined]
        self._workspace_or_arm(point, other_arm, "point")
        self._no_motion_with_arm(kind, other_arm, velocity_m_s, amplitude_m)
        if with_axis:
            if point is not None and axis is None:
                raise ConfigError(f"{kind}.axis", None, "the line's direction, a nonzero 3-vector")
            if other_arm is not None and axis is not None:
                raise ConfigError(
                    f"{kind}.axis", _plain(axis), "no axis with other_arm (its shaft is the line)"
                )
        motion = Motion.build(kind, velocity_m_s, amplitude_m, frequency_hz, direction)
        self.point = None if point is None else _vec3(point, f"{kind}.point")
        if with_axis:
            self.axis = None if axis is None else _vec3(axis, f"{kind}.axis", unit=True)
        return motion


def _q0_states(ws: Any) -> list[Any]:
    out, j = [], 0
    for r in ws.robots:
        out.append(r.state(ws.q0[j : j + r.n]))
        j += r.n
    return out


# -- point - point --------------------------------------------------------------------------------
@register_constraint("point_point")
class PointPoint(_Pair):
    """Tooltip of ``arm`` to a point: D = |t - p|^2 ([VFI] Eq. 22), bound ``radius_m``.

    Safe zone: a keep-in sphere about p; restricted: a keep-out sphere. p is a workspace
    ``point`` (moving with the motion parameters: zeta = -2 (t - p) . p_dot) or the tooltip
    of ``other_arm`` (a tooltip-tooltip distance: J_other = -2 (t - p)^T J_t,other).
    """

    keywords = pair_keywords("arm", "radius_m", "zone", ("point", None), ("other_arm", None))

    @classmethod
    def example(cls, workspace: Any) -> PointPoint:
        t2 = _q0_states(workspace)[1].t
        return cls(
            arm=1, point=t2 + np.array([0.001, 0.0, 0.0]), radius_m=0.005, zone="safe", eta=20.0,
            velocity_m_s=[0.0005, 0.0, 0.0], amplitude_m=0.001, frequency_hz=0.5, direction=[0, 0, 1],
        )

    def kernel_spec(self) -> KernelSpec:
        if self.other_arm is not None:
            return KernelSpec(point_point.ROW, (self.arm, self.other_arm), _NO_POINT, 1)
        return KernelSpec(
            point_point.ROW, (self.arm,), {"point": self.point, "motion": self.motion.params}
        )


# -- point - line ---------------------------------------------------------------------------------
@register_constraint("point_line")
class PointLine(_Pair):
    """Tooltip of ``arm`` to a line: D = |t x l - m|^2 ([VFI] Eq. 32), bound ``radius_m``.

    The line is a workspace line through ``point`` along ``axis`` (a cylinder: safe, stay
    within radius_m of the axis; restricted, stay out), moving with the motion parameters
    (l_dot = 0, m_dot = p_dot x l, zeta = -2 e . (p_dot x l)); or the shaft line of
    ``other_arm`` (then the row is the LVF cylinder's, with the arms' roles swapped).
    """

    keywords = pair_keywords("arm", "radius_m", "zone", ("point", None), ("axis", None), ("other_arm", None))
    with_axis = True

    @classmethod
    def example(cls, workspace: Any) -> PointLine:
        t2 = _q0_states(workspace)[1].t
        return cls(
            arm=1, point=t2 + np.array([0.0, 0.0, 0.004]), axis=[1.0, 0.2, 0.0], radius_m=0.002,
            zone="restricted", eta=20.0, amplitude_m=0.001, frequency_hz=0.4, direction=[0, 1, 1],
        )

    def kernel_spec(self) -> KernelSpec:
        if self.other_arm is not None:  # the other arm's shaft line to this arm's tooltip
            return KernelSpec(line_point.ROW, (self.other_arm, self.arm), _NO_POINT, 1)
        return KernelSpec(
            point_line.ROW, (self.arm,),
            {"point": self.point, "axis": self.axis, "motion": self.motion.params},
        )


# -- line - point ---------------------------------------------------------------------------------
@register_constraint("line_point")
class LinePoint(_Pair):
    """Shaft line of ``arm`` to a point: D = |p x l - m|^2 ([VFI] Eq. 34), bound ``radius_m``.

    Safe zone: the shaft passes within radius_m of p (the entry sphere); restricted: it
    keeps clear of p. p is a workspace ``point`` (moving: zeta = 2 e . (p_dot x l)) or the
    tooltip of ``other_arm`` (the LVF cylinder: R2's tooltip within r_max of R1's shaft).
    """

    keywords = pair_keywords("arm", "radius_m", "zone", ("point", None), ("other_arm", None))

    @classmethod
    def example(cls, workspace: Any) -> LinePoint:
        s2 = _q0_states(workspace)[1]
        return cls(
            arm=1, point=s2.t - 0.02 * s2.l, radius_m=0.003, zone="safe", eta=20.0,
            amplitude_m=0.001, frequency_hz=0.3, direction=[1.0, 0.0, 0.0],
        )

    def kernel_spec(self) -> KernelSpec:
        if self.other_arm is not None:
            return KernelSpec(line_point.ROW, (self.arm, self.other_arm), _NO_POINT, 1)
        return KernelSpec(
            line_point.ROW, (self.arm,), {"point": self.point, "motion": self.motion.params}
        )


# -- point - plane --------------------------------------------------------------------------------
@register_constraint("point_plane")
class PointPlane(_Pair):
    """Tooltip of ``arm`` to a workspace plane <x, n> = d(t), signed: D = <t, n> - d(t)
    ([VFI] Eq. 59), bound 0.

    ``zone="restricted"`` keeps the tooltip on the normal's side (<t, n> >= d: a floor or
    wall), ``"safe"`` on the other. The plane ``normal``, ``offset_m`` = d0 and the motion
    (``direction`` defaults to the normal): d(t) = d0 + <o(t), n>, zeta = -d_dot.
    """

    squared = False

    keywords = pair_keywords("arm", "normal", "offset_m", "zone")
    #: the unit normal n and the offset d0 (m)
    normal: Vec3
    offset_m: float

    def _primitive(self, v: dict[str, Any]) -> Motion:
        n = _vec3(v["normal"], "point_plane.normal", unit=True)
        d0 = finite_value(v["offset_m"], "point_plane.offset_m", "a finite offset (m)")
        motion = Motion.build(
            "point_plane", v["velocity_m_s"], v["amplitude_m"], v["frequency_hz"], v["direction"], n
        )
        self.normal = n
        self.offset_m = d0
        # d(t) = d0 + d_rate t + A_n sin(2 pi f t), row type point_plane's form
        vx, vy, vz, ax, ay, az, f = motion.params
        self._plane = (d0, ax * n[0] + ay * n[1] + az * n[2], f, vx * n[0] + vy * n[1] + vz * n[2])
        self._coeffs = (*n, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        return motion

    def _bound(self, v: dict[str, Any]) -> float:
        return 0.0

    @classmethod
    def example(cls, workspace: Any) -> PointPlane:
        t2 = _q0_states(workspace)[1].t
        n = np.array([0.0, 0.3, 1.0]) / math.hypot(0.3, 1.0)
        return cls(
            arm=1, normal=n, offset_m=fla.dot(t2, n) - 0.003, zone="restricted", eta=20.0,
            velocity_m_s=[0.0, 0.0, 0.0005], amplitude_m=0.001, frequency_hz=0.3,
        )

    def plane_offset(self, t: float) -> tuple[float, float]:
        """(d(t), d_dot(t)) (``vfkit.geometry.plane_offset``)."""
        d0, amp, f, d_rate = self._plane
        return _plane_offset(d0, amp, f, d_rate, t)  # type: ignore[no-any-return]

    def kernel_spec(self) -> KernelSpec:
        d0, amp, f, d_rate = self._plane
        return KernelSpec(
            point_plane.ROW, (self.arm,),
            {"normal": self.normal, "d0": d0, "amplitude": amp, "frequency": f, "d_rate": d_rate},
        )


# -- plane - point --------------------------------------------------------------------------------
@register_constraint("plane_point")
class PlanePoint(_Pair):
    """A plane of ``arm`` to a point: the plane through the tooltip t with normal along the
    shaft l ([VFI] Eqs. 55-56, a plane on the robot), signed D = <p - t, l> (how far p lies
    ahead of the tooltip along the shaft), bound ``offset_m``.

    ``zone="restricted"``: D >= offset_m (the tooltip stays at least offset_m short of p's
    depth; a depth stop), ``"safe"``: D <= offset_m. J = -l^T J_t + (p - t)^T J_l. p is a
    workspace ``point`` (moving: zeta = p_dot . l) or the tooltip of ``other_arm`` (the
    LVF planes: R2's tooltip between d_min and d_max along R1's shaft).
    """

    squared = False

    keywords = pair_keywords("arm", "offset_m", "zone", ("point", None), ("other_arm", None))
    #: the bound along the shaft (m)
    offset_m: float

    def _bound(self, v: dict[str, Any]) -> float:
        self.offset_m = finite_value(v["offset_m"], "plane_point.offset_m", "a finite offset (m)")
        return self.offset_m

    @classmethod
    def example(cls, workspace: Any) -> PlanePoint:
        s1 = _q0_states(workspace)[0]
        return cls(
            arm=0, point=s1.t + 0.005 * s1.l, offset_m=0.008, zone="safe", eta=20.0,
            amplitude_m=0.001, frequency_hz=0.5, direction=[0.0, 0.0, 1.0],
        )

    def kernel_spec(self) -> KernelSpec:
        if self.other_arm is not None:
            return KernelSpec(plane_point.ROW, (self.arm, self.other_arm), _NO_POINT, 1)
        return KernelSpec(
            plane_point.ROW, (self.arm,), {"point": self.point, "motion": self.motion.params}
        )


# -- line - line ----------------------------------------------------------------------------------
@register_constraint("line_line")
class LineLine(_Pair):
    """Shaft line of ``arm`` to a line, squared: D = (l1.m2 + m1.l2)^2 / |l1 x l2|^2
    ([VFI] Eqs. 39-47; row type ``vfkit.rowtypes.line_line``), bound ``radius_m``.

    The second line is the shaft line of ``other_arm`` (both infinite lines; no residual)
    or a workspace line through ``point`` along ``axis``, moving with the motion
    parameters (m2_dot = p_dot x axis). Lines closer to parallel than sin^2 = 1e-12 use the
    parallel-line distance.
    """

    keywords = pair_keywords("arm", "radius_m", "zone", ("point", None), ("axis", None), ("other_arm", None))
    with_axis = True

    @classmethod
    def example(cls, workspace: Any) -> LineLine:
        t2 = _q0_states(workspace)[1].t
        return cls(
            arm=1, point=t2 + np.array([0.0, 0.0, 0.005]), axis=[0.0, 1.0, 0.2], radius_m=0.002,
            zone="restricted", eta=20.0, velocity_m_s=[0.0, 0.0, 0.0005], amplitude_m=0.001,
            frequency_hz=0.4, direction=[1.0, 0.0, 0.0],
        )

    def kernel_spec(self) -> KernelSpec:
        if self.other_arm is not None:
            return KernelSpec(line_line.ROW, (self.arm, self.other_arm), _NO_LINE, 1)
        return KernelSpec(
            line_line.ROW, (self.arm,),
            {"point": self.point, "axis": self.axis, "motion": self.motion.params},
        )


# -- segment - segment ----------------------------------------------------------------------------
@register_constraint("segment_segment")
class SegmentSegment(_Pair):
    """The shaft segments [t - L l, t] of ``arm`` and ``other_arm``, squared distance between
    their closest points (docs/vfi.md section 2, envelope Jacobian), bound ``radius_m``.

    ``zone="restricted"`` keeps the shafts apart (``ShaftShaft`` with r_min = radius_m),
    ``"safe"`` keeps them within radius_m of each other. Both are driven: no residual.
    """

    keywords = pair_keywords("radius_m", "zone", ("arm", 0), ("other_arm", 1), moving=False)

    def _primitive(self, v: dict[str, Any]) -> None:
        if v["other_arm"] is None:
            raise ConfigError("segment_segment.other_arm", None, "the arm of the second shaft")
        return None

    @classmethod
    def example(cls, workspace: Any) -> SegmentSegment:
        return cls(radius_m=0.02, zone="safe", eta=20.0)

    def kernel_spec(self) -> KernelSpec:
        return KernelSpec(segment_segment.ROW, (self.arm, self.other_arm), {})  # type: ignore[arg-type]


PAIR_TYPES = (PointPoint, PointLine, LinePoint, PointPlane, PlanePoint, LineLine, SegmentSegment)
