"""The compiled row types: every module of this package is one, imported here (there is no
list to keep).

A row type is a numba ``geometry`` function (an arm's geometry in; the distance, the
coefficient blocks of the row's arms and the residual out) with a named parameter schema
(``vfkit.rowtypes.base``), registered once in its module under the module's name
(``ROW_TYPES[name]``, also the module's ``ROW``). The kernel's dispatch
(``vfkit.kernel.dispatch``, generated from this registry), the Python packing
(``RowType.pack``) and the reference path (``RowType.evaluate``) all come from it. Which
constraint uses which type: each module's docstring and docs/vfi.md (section 5, and
section 4 for the rate limit ``entry_speed``).
"""

import importlib
import pkgutil

from vfkit.rowtypes.base import (
    FIRST_EXTERN_CODE,
    ROW_TYPES,
    ROW_TYPES_BY_CODE,
    Param,
    RowType,
    offsets,
    register_row_type,
)

for _module in sorted(m.name for m in pkgutil.iter_modules(__path__)):
    if _module != "base":
        importlib.import_module(f"{__name__}.{_module}")

__all__ = [
    "FIRST_EXTERN_CODE",
    "ROW_TYPES",
    "ROW_TYPES_BY_CODE",
    "Param",
    "RowType",
    "offsets",
    "register_row_type",
]
