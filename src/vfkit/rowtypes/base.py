"""What a compiled row type is: a numba geometry function and a named parameter schema.

A row type is declared once, in one module (see ``vfkit.rowtypes.point_point`` and
docs/extending.md)::

    PARAMS = (Param("point", 3), Param("motion", 7))   # the float parameters, in order
    P_POINT, P_MOTION = offsets(PARAMS)                 # their offsets in the row's floats

    @njit(cache=True)
    def geometry(ga, gb, La, Lb, p, flag, t, ca, cb):
        ...                                             # reads p[P_POINT], p[P_MOTION + 6] ...
        return D, zeta

    ROW = register_row_type("point_point", geometry, PARAMS, code=7)

``geometry`` gets the geometry vectors of the row's two arms (``ga``, ``gb``: t, l, m, s at
the ``vfkit.geometry.G_*`` offsets; ``gb`` is ``ga`` for a one-arm row), their instrument
lengths, the row's float parameters ``p``, its integer ``flag`` (a variant, e.g. "the
second primitive is the other arm's"), the time, and two zeroed blocks of ``GEOM_ROWS``
coefficients ``ca``, ``cb`` it fills (J_arm = c . [J_t; J_l; J_m]); it returns the distance
D and the residual zeta. From that one declaration:

* the kernel calls ``geometry`` for every row of the type (``vfkit.kernel.dispatch``, made
  from this registry: a built-in type by its code, any other through its compiled C entry
  point, see ``extern_address``);
* ``RowType.pack`` turns a constraint's parameters, given by name, into the row's floats,
  in the schema's order; a missing, unknown or wrongly sized parameter is an error naming it;
* ``RowType.evaluate`` is the reference path's ``coefficients``: the same ``geometry`` run
  as plain Python (``vfkit.geometry.python_twin``).

``register_row_type`` checks the schema against the function: every ``P_<NAME>`` global the
geometry reads must be a parameter of the schema at the offset ``offsets`` gives, and every
parameter must be read, so a parameter order or name cannot be wrong silently.
"""

from __future__ import annotations

import types as pytypes
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from llvmlite import ir
from numba import carray, cfunc, types
from numba.core.registry import CPUDispatcher
from numba.extending import intrinsic

from vfkit.errors import ConfigError
from vfkit.geometry import G_SIZE, python_twin
from vfkit.layout import GEOM_ROWS

#: float parameters a row type may have (the kernel's row table has N_FPAR - F_P of them)
MAX_PARAMS = 15
#: codes from here on are row types outside vfkit: the kernel calls them by address
FIRST_EXTERN_CODE = 1000


class Param(NamedTuple):
    """One named float parameter (``size`` floats) of a row type."""

    name: str
    size: int = 1


def offsets(params: Sequence[Param]) -> tuple[int, ...]:
    """Each parameter's offset in the row's floats (the schema's order)."""
    out, k = [], 0
    for p in params:
        out.append(k)
        k += p.size
    return tuple(out)


class RowType:
    """A registered compiled row type (see the module docstring)."""

    def __init__(
        self, name: str, geometry: Any, params: Sequence[Param], code: int, doc: str = ""
    ) -> None:
        self.name = name
        self.geometry = geometry
        self.params = tuple(params)
        self.code = code
        self.doc = doc
        self.offsets = dict(zip((p.name for p in self.params), offsets(self.params)))
        self.size = sum(p.size for p in self.params)
        self._py = python_twin(geometry)
        self._address: int | None = None

    @property
    def builtin(self) -> bool:
        return self.code < FIRST_EXTERN_CODE

    def pack(self, values: Mapping[str, Any], owner: str = "") -> tuple[float, ...]:
        """The row's float parameters from ``values`` (name -> float or sequence of floats),
        in the schema's order; exactly the schema's names, each of its size."""
        where = owner or self.name
        unknown = [k for k in values if k not in self.offsets]
        if unknown:
            raise ConfigError(
                f"{where}.kernel_params", unknown[0],
                f"a parameter of row type {self.name!r}: {', '.join(self.offsets) or 'none'}",
            )
        out: list[float] = []
        for p in self.params:
            if p.name not in values:
                raise ConfigError(
                    f"{where}.kernel_params", None, f"parameter {p.name!r} of row type {self.name!r}"
                )
            v = values[p.name]
            flat = [float(v)] if np.ndim(v) == 0 else [float(x) for x in np.asarray(v, dtype=float).ravel()]
            if len(flat) != p.size:
                raise ConfigError(f"{where}.{p.name}", v, f"{p.size} float(s) (row type {self.name!r})")
            out.extend(flat)
        return tuple(out)

    def evaluate(
        self, ga: Sequence[float], gb: Sequence[float], La: float, Lb: float,
        p: Sequence[float], flag: int, t: float,
    ) -> tuple[float, tuple[float, ...], tuple[float, ...], float]:
        """(D, ca, cb, zeta): ``geometry`` as plain Python on the arms' geometry vectors."""
        ca = [0.0] * GEOM_ROWS
        cb = [0.0] * GEOM_ROWS
        D, zeta = self._py(ga, gb, La, Lb, p, flag, t, ca, cb)
        return D, tuple(ca), tuple(cb), zeta

    def extern_address(self) -> int:
        """The address of this type's C entry point (compiled on first use, not cached on
        disk): what the kernel calls for a type it was not compiled with."""
        if self._address is None:
            self._address = _make_extern(self.geometry, max(self.size, 1))
        return self._address

    def __repr__(self) -> str:
        return f"RowType({self.name!r}, code={self.code}, params={[tuple(p) for p in self.params]})"


#: every registered row type by name, and by code
ROW_TYPES: dict[str, RowType] = {}
ROW_TYPES_BY_CODE: dict[int, RowType] = {}


def register_row_type(
    name: str, geometry: Any, params: Sequence[Param], *, code: int | None = None, doc: str = ""
) -> RowType:
    """Register a compiled row type (see the module docstring). ``code`` (1 to
    ``FIRST_EXTERN_CODE - 1``) is given by vfkit's own, built-in types, each the module
    ``vfkit.rowtypes.<name>``, before the kernel generates its dispatch from them
    (``seal_builtins``); a type outside vfkit leaves it out and gets one from
    ``FIRST_EXTERN_CODE`` on (called through its C entry point). Checks the schema against
    ``geometry``."""
    if not isinstance(name, str) or not name:
        raise ConfigError("row type name", name, "a non-empty string")
    if name in ROW_TYPES:
        old = ROW_TYPES[name]
        if getattr(old.geometry, "py_func", None) is getattr(geometry, "py_func", 0):
            return old  # the same declaration registered again
        raise ConfigError("row type name", name, f"a name not taken (by {old.geometry})")
    if not isinstance(geometry, CPUDispatcher):
        raise ConfigError(f"{name}.geometry", geometry, "a numba @njit function")
    params = tuple(Param(*p) if not isinstance(p, Param) else p for p in params)
    _check_schema(name, geometry, params)
    if code is None:
        code = max([FIRST_EXTERN_CODE - 1, *ROW_TYPES_BY_CODE]) + 1
    elif code in ROW_TYPES_BY_CODE:
        raise ConfigError(f"{name}.code", code, f"a code not taken (by {ROW_TYPES_BY_CODE[code].name!r})")
    elif code < FIRST_EXTERN_CODE:
        _check_builtin(name, geometry, code)
    rt = RowType(name, geometry, params, code, doc)
    ROW_TYPES[name] = rt
    ROW_TYPES_BY_CODE[code] = rt
    return rt


def _check_builtin(name: str, geometry: Any, code: int) -> None:
    """A built-in type (a code under ``FIRST_EXTERN_CODE``) is the module ``vfkit.rowtypes.<name>``
    (its one name), registered before the kernel generated its dispatch (``seal_builtins``)."""
    if not 0 < code < FIRST_EXTERN_CODE:
        raise ConfigError(f"{name}.code", code, f"a built-in code from 1 to {FIRST_EXTERN_CODE - 1}")
    module = getattr(geometry.py_func, "__module__", "")
    if module != f"{__package__}.{name}":
        raise ConfigError(
            f"{name}.code", code,
            f"no code for a type outside vfkit ({module}): a built-in type is the module "
            f"{__package__}.{name}",
        )
    if _SEALED:
        raise ConfigError(
            f"{name}.code", code,
            "no code: the kernel's dispatch is made (vfkit.kernel imported); a type registered now "
            "gets a code of its own and is called through its C entry point",
        )


#: set once the kernel made its dispatch from the built-in types (``seal_builtins``)
_SEALED: list[bool] = []


def seal_builtins() -> tuple[RowType, ...]:
    """The built-in row types (those with a code under ``FIRST_EXTERN_CODE``), by code, for the
    kernel's dispatch (``vfkit.kernel.dispatch``); from now on a built-in code is refused."""
    _SEALED.append(True)
    return tuple(rt for _, rt in sorted(ROW_TYPES_BY_CODE.items()) if rt.builtin)


def _check_schema(name: str, geometry: Any, params: tuple[Param, ...]) -> None:
    seen = set()
    for p in params:
        if not (isinstance(p.name, str) and p.name.isidentifier()) or p.name in seen:
            raise ConfigError(f"{name}.params", p.name, "distinct parameter names (identifiers)")
        if not isinstance(p.size, int) or p.size < 1:
            raise ConfigError(f"{name}.{p.name}", p.size, "a size of at least 1 float")
        seen.add(p.name)
    total = sum(p.size for p in params)
    if total > MAX_PARAMS:
        raise ConfigError(f"{name}.params", total, f"at most {MAX_PARAMS} floats in all")
    py = geometry.py_func
    reads = _names_read(py.__code__)
    glb = py.__globals__
    expected = dict(zip((p.name for p in params), offsets(params)))
    for n in sorted(reads):
        if not n.startswith("P_"):
            continue
        pname = n[2:].lower()
        if pname not in expected:
            raise ConfigError(
                f"{name}.params", pname,
                f"a declared parameter: geometry reads {n}, the schema has {list(expected) or 'none'}",
            )
        if glb.get(n) != expected[pname]:
            raise ConfigError(
                f"{name}.{pname}", glb.get(n),
                f"offset {expected[pname]} ({n} = offsets(PARAMS) in schema order)",
            )
    for pname in expected:
        if f"P_{pname.upper()}" not in reads:
            raise ConfigError(
                f"{name}.{pname}", None,
                f"a parameter geometry reads (as P_{pname.upper()}), or not declared",
            )


def _names_read(code: pytypes.CodeType) -> set[str]:
    out = set(code.co_names)
    for c in code.co_consts:
        if isinstance(c, pytypes.CodeType):
            out |= _names_read(c)
    return out


# -- row types outside vfkit: called by address from the compiled kernel ------------------------
_D = types.float64
_PD = types.CPointer(types.float64)
#: the C entry point of a row type: (ga, gb, La, Lb, p, flag, t, ca, cb, zeta_out) -> D
EXTERN_SIGNATURE = _D(_PD, _PD, _D, _D, _PD, types.int64, _D, _PD, _PD, _PD)


def _make_extern(geometry: Any, n_params: int) -> int:
    @cfunc(EXTERN_SIGNATURE)
    def entry(ga, gb, la, lb, p, flag, t, ca, cb, zeta):  # type: ignore[no-untyped-def]
        D, z = geometry(
            carray(ga, G_SIZE), carray(gb, G_SIZE), la, lb, carray(p, n_params), flag, t,
            carray(ca, GEOM_ROWS), carray(cb, GEOM_ROWS),
        )
        zeta[0] = z
        return D

    _KEEP.append(entry)  # the address stays valid while the cfunc lives
    return int(entry.address)  # type: ignore[arg-type]


_KEEP: list[Any] = []


@intrinsic
def call_extern(typingctx, addr, ga, gb, la, lb, p, flag, t, ca, cb, zeta):  # type: ignore[no-untyped-def]
    """Call the C entry point at ``addr`` (``EXTERN_SIGNATURE``; the pointers as int64)."""
    i64, f64 = types.int64, types.float64
    sig = f64(i64, i64, i64, f64, f64, i64, i64, f64, i64, i64, i64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        dbl = ir.DoubleType()
        dp = dbl.as_pointer()
        fnty = ir.FunctionType(dbl, [dp, dp, dbl, dbl, dp, ir.IntType(64), dbl, dp, dp, dp])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        a = args

        def ptr(v):  # type: ignore[no-untyped-def]
            return builder.inttoptr(v, dp)

        return builder.call(
            fn, [ptr(a[1]), ptr(a[2]), a[3], a[4], ptr(a[5]), a[6], a[7], ptr(a[8]), ptr(a[9]), ptr(a[10])]
        )

    return sig, codegen
