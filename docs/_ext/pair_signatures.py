"""A griffe extension for the API reference (mkdocs.yml): the constructor of each pair type of
``vfkit.constraints.pairs``, which is made at import from the type's ``keywords`` table
(``pair_keywords``) and so is not in the source that griffe reads. Its signature is taken
from the class itself (``inspect.signature``: the keywords, annotations and defaults)."""

from __future__ import annotations

import importlib
import inspect
from typing import Any

import griffe

_KIND = {
    inspect.Parameter.POSITIONAL_ONLY: griffe.ParameterKind.positional_only,
    inspect.Parameter.POSITIONAL_OR_KEYWORD: griffe.ParameterKind.positional_or_keyword,
    inspect.Parameter.VAR_POSITIONAL: griffe.ParameterKind.var_positional,
    inspect.Parameter.KEYWORD_ONLY: griffe.ParameterKind.keyword_only,
    inspect.Parameter.VAR_KEYWORD: griffe.ParameterKind.var_keyword,
}


class PairSignatures(griffe.Extension):
    """Give every class with a ``keywords`` table its real ``__init__`` signature."""

    def on_class_members(self, *, node: Any, cls: griffe.Class, agent: Any, **kwargs: Any) -> None:
        if "keywords" not in cls.members or cls.module.path != "vfkit.constraints.pairs":
            return
        obj = getattr(importlib.import_module(cls.module.path), cls.name)
        sig = inspect.signature(obj.__init__)
        params = [
            griffe.Parameter(
                p.name,
                annotation=None if p.annotation is p.empty else str(p.annotation),
                kind=_KIND[p.kind],
                default=None if p.default is p.empty else repr(p.default),
            )
            for p in sig.parameters.values()
        ]
        init = griffe.Function("__init__", lineno=0, endlineno=0, parent=cls,
                               parameters=griffe.Parameters(*params), returns="None")
        cls.set_member("__init__", init)
