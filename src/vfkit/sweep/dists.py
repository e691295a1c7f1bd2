"""The distributions a sweep spec draws from (docs/sweep.md, "Distributions"): ``Dist`` and
``parse_dist``, which checks one and refuses a bad one naming the field."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from vfkit.errors import ConfigError, did_you_mean

#: distributions and their keys (docs/sweep.md, "Distributions")
DISTRIBUTIONS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    # kind: (required keys, optional keys)
    "fixed": (("value",), ()),
    "uniform": (("low", "high"), ()),
    "loguniform": (("low", "high"), ()),
    "normal": (("mean", "sd"), ("low", "high")),
    "lognormal": (("median", "sigma"), ("low", "high")),
    "choice": (("values",), ()),
}


@dataclass(frozen=True)
class Dist:
    """One distribution: ``kind`` (a key of DISTRIBUTIONS) and its parameters."""

    kind: str
    args: tuple[tuple[str, Any], ...]

    def arg(self, k: str, default: Any = None) -> Any:
        return dict(self.args).get(k, default)

    def sample(self, rng: np.random.Generator) -> Any:
        """One draw (a bounded normal or lognormal by its inverse CDF: one uniform per draw)."""
        from scipy.stats import norm

        a = dict(self.args)
        if self.kind == "fixed":
            return a["value"]
        if self.kind == "choice":
            return a["values"][int(rng.integers(len(a["values"])))]
        u = float(rng.uniform())
        if self.kind == "uniform":
            return a["low"] + u * (a["high"] - a["low"])
        if self.kind == "loguniform":
            return float(math.exp(math.log(a["low"]) + u * (math.log(a["high"]) - math.log(a["low"]))))
        if self.kind == "normal":
            mu, sd, tr = a["mean"], a["sd"], (lambda x: x)
        else:  # lognormal: ln x ~ N(ln median, sigma)
            mu, sd, tr = math.log(a["median"]), a["sigma"], math.exp
        lo = a.get("low")
        hi = a.get("high")
        to_z = (lambda x: (x - mu) / sd) if self.kind == "normal" else (lambda x: (math.log(x) - mu) / sd)
        c_lo = float(norm.cdf(to_z(lo))) if lo is not None else 0.0
        c_hi = float(norm.cdf(to_z(hi))) if hi is not None else 1.0
        p = min(max(c_lo + u * (c_hi - c_lo), 1e-300), 1.0 - 1e-16)
        x = float(tr(mu + sd * float(norm.ppf(p))))
        if lo is not None:
            x = max(x, lo)
        if hi is not None:
            x = min(x, hi)
        return x

    def describe(self) -> str:
        a = dict(self.args)
        if self.kind == "fixed":
            return f"{a['value']}"
        if self.kind == "choice":
            return f"one of {list(a['values'])}"
        if self.kind in ("uniform", "loguniform"):
            return f"{self.kind}({a['low']:g}, {a['high']:g})"
        b = ""
        if "low" in a or "high" in a:
            b = f" in [{a.get('low', '-inf')}, {a.get('high', 'inf')}]"
        if self.kind == "normal":
            return f"normal(mean {a['mean']:g}, sd {a['sd']:g}){b}"
        return f"lognormal(median {a['median']:g}, sigma {a['sigma']:g}){b}"


def _is_num(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def parse_dist(v: Any, where: str, *, numeric: bool = True) -> Dist:
    """A distribution from a number (fixed) or a table ``{dist = "uniform", low = .., high = ..}``."""
    if _is_num(v):
        return Dist("fixed", (("value", float(v)),))
    if not numeric and isinstance(v, (bool, str)):
        return Dist("fixed", (("value", v),))
    if not isinstance(v, Mapping):
        raise ConfigError(
            where, v, f"a number or a table {{dist = ..., ...}} with dist one of {list(DISTRIBUTIONS)}"
        )
    kind = v.get("dist")
    if kind not in DISTRIBUTIONS:
        raise ConfigError(
            f"{where}.dist", kind, f"one of {list(DISTRIBUTIONS)}{did_you_mean(str(kind), DISTRIBUTIONS)}"
        )
    req, opt = DISTRIBUTIONS[kind]
    for k in v:
        if k != "dist" and k not in req + opt:
            raise ConfigError(
                f"{where}.{k}",
                v[k],
                f"a key of a {kind} distribution{did_you_mean(k, req + opt)}: {list(req + opt)}",
            )
    for k in req:
        if k not in v:
            raise ConfigError(f"{where}.{k}", None, f"given: a {kind} distribution needs {list(req)}")
    args: dict[str, Any] = {}
    if kind == "choice":
        vals = v["values"]
        if not isinstance(vals, list) or not vals:
            raise ConfigError(f"{where}.values", vals, "a non-empty list")
        if numeric and not all(_is_num(x) for x in vals):
            raise ConfigError(f"{where}.values", vals, "finite numbers")
        args["values"] = tuple(float(x) if _is_num(x) else x for x in vals)
        return Dist(kind, tuple(args.items()))
    if kind == "fixed":
        x = v["value"]
        if numeric and not _is_num(x):
            raise ConfigError(f"{where}.value", x, "a finite number")
        return Dist(kind, (("value", float(x) if _is_num(x) else x),))
    for k in req + opt:
        if k in v:
            if not _is_num(v[k]):
                raise ConfigError(f"{where}.{k}", v[k], "a finite number")
            args[k] = float(v[k])
    lo, hi = args.get("low"), args.get("high")
    if lo is not None and hi is not None and not lo < hi:
        raise ConfigError(f"{where}.low", lo, f"less than high ({hi})")
    if kind == "loguniform" and lo is not None and lo <= 0:
        raise ConfigError(
            f"{where}.low", lo, "a value > 0 (a log-uniform distribution is over positive values)"
        )
    if kind == "normal" and args["sd"] <= 0:
        raise ConfigError(f"{where}.sd", args["sd"], "a standard deviation > 0")
    if kind == "lognormal":
        if args["median"] <= 0:
            raise ConfigError(f"{where}.median", args["median"], "a median > 0")
        if args["sigma"] <= 0:
            raise ConfigError(f"{where}.sigma", args["sigma"], "a log standard deviation > 0")
        if lo is not None and lo < 0:
            raise ConfigError(f"{where}.low", lo, "a bound >= 0 (a lognormal value is positive)")
    if kind in ("normal", "lognormal") and (lo is not None or hi is not None):
        from scipy.stats import norm

        mu = args["mean"] if kind == "normal" else math.log(args["median"])
        sd = args["sd"] if kind == "normal" else args["sigma"]

        def z(x: float) -> float:
            if kind == "lognormal":
                return -math.inf if x <= 0 else (math.log(x) - mu) / sd
            return (x - mu) / sd

        mass = float(norm.cdf(z(hi)) if hi is not None else 1.0) - float(
            norm.cdf(z(lo)) if lo is not None else 0.0
        )
        if mass < 1e-9:
            raise ConfigError(
                f"{where}", dict(v), "bounds low/high that keep some of the distribution (they cut it all)"
            )
    return Dist(kind, tuple(args.items()))
