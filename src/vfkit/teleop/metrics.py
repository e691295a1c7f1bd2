"""Trial metrics from a logged time series (all computed after the run, vectorised).

* completion_time_s: when the accumulated angle of R2's tooltip about R1's shaft reached
  4 pi (NaN if the trial timed out).
* mean_error_mm: mean | ||radial(t2 - t1)|| - r_guide | over the looping phase (start to
  completion), the distance from R2's tooltip to the guide cylinder surface (infinite
  cylinder of radius r_guide about R1's shaft line, as the TGC's D_{l_z1,t2}).
* shaft collisions: centre-line segment distance below r_min (3.5 mm = two radii); events
  are entries into that state, plus the time spent in it.
* anatomy collisions: with the MuJoCo scene (``vfkit.mjscene``, ribs and thoracic wall), the
  signed instrument-anatomy distance of ``Scene.anatomy_distances`` sampled every
  ``scene_stride_s`` (25 ms: a call costs about 0.5 ms); negative = penetration. Without
  the scene (no MuJoCo): shaft points deeper than ``wall_allowance_m`` past the entry
  point that lie outside the analytic cavity ellipsoid.
* max entry-sphere distance: shaft line to entry point, per arm.
* anatomy clearance (with mesh keep-outs in the preset, ``anatomy_clearances``): each arm's
  smallest signed distance from the preset's meshes, of its tooltip and of its shaft inside
  the body (from the tooltip to ``SHAFT_PORT_GAP_M`` short of its entry point), every 5 ms
  and at every step around the smallest.
* force mean and peak: norm of the force on the right master (master 2).
* LVF: R2's tooltip inside the region r <= r_max, d_min <= <t2 - t1, l1> <= d_max; the
  violation is how far outside (m), and whether it ever left after first entering.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit.constraints.mesh import mesh_clearance
from vfkit.geometry import closest_parameters_rows
from vfkit.presets import build_constraint
from vfkit.quat import Array
from vfkit.workspace import Thorax


def segment_distances(p0: Array, p1: Array, q0: Array, q1: Array) -> Array:
    """Distances between segments [p0, p1] and [q0, q1], row-wise (N x 3 inputs), at the
    closest points of ``vfkit.geometry.closest_parameters`` (the shaft-shaft row's own, with
    its parallel threshold: the metric and the constraint agree on which points are closest)."""
    p0, p1, q0, q1 = (np.ascontiguousarray(x, dtype=float) for x in (p0, p1, q0, q1))
    s = np.empty(p0.shape[0])
    t = np.empty(p0.shape[0])
    closest_parameters_rows(p0, p1, q0, q1, s, t)
    cp = p0 + s[:, None] * (p1 - p0)
    cq = q0 + t[:, None] * (q1 - q0)
    return fla.row_norms(cp - cq)


def line_point_distances(tip: Array, l: Array, p: Array) -> Array:
    """Per sample: the distance (m) from point ``p`` to the line through ``tip[k]`` along the
    unit ``l[k]`` (e.g. a shaft to its entry point)."""
    d = p[None, :] - tip
    return fla.row_norms(np.cross(d, l))


def _events(mask: Array) -> int:
    if mask.size == 0:
        return 0
    m = mask.astype(np.int8)
    return int(m[0] + np.count_nonzero(np.diff(m) == 1))


def shaft_distance_series(log: dict[str, Array], length_m: float) -> Array:
    """Per sample: the distance (m) between the two instrument shafts as segments of length
    ``length_m`` ending at the tooltips (what shaft-shaft avoidance keeps above r_min)."""
    t1, t2, l1, l2 = log["tip1"], log["tip2"], log["l1"], log["l2"]
    return segment_distances(t1 - length_m * l1, t1, t2 - length_m * l2, t2)


def guide_error_series(log: dict[str, Array], r_guide_m: float) -> tuple[Array, Array, Array]:
    """(signed radial error m, axial offset of t2 along l1 m, radial distance m)."""
    d = log["tip2"] - log["tip1"]
    l1 = log["l1"]
    ax = fla.row_dots(d, l1)
    rad = fla.row_norms(d - ax[:, None] * l1)
    return rad - r_guide_m, ax, rad


def anatomy_collisions(
    log: dict[str, Array],
    *,
    entry_points: tuple[Array, Array],
    thorax: Thorax,
    wall_allowance_m: float = 0.004,
    samples: int = 8,
    workspace: Any = None,
    scene_stride_s: float = 0.025,
    geoms_hit: set[str] | None = None,
    scene_options: dict[str, Any] | None = None,
) -> tuple[int, float]:
    """(events, time in s) with some inside-thorax shaft point outside the cavity wall."""
    n = len(log["t"])
    if n == 0:
        return 0, 0.0
    dt = float(log["t"][1] - log["t"][0]) if n > 1 else 0.0
    if workspace is not None and "q" in log:
        try:  # imported here, not at the top: without MuJoCo the metric uses the analytic cavity
            from vfkit.mjscene import build_scene
        except ImportError:  # no MuJoCo: the analytic cavity below
            build_scene = None  # type: ignore[assignment]
        if build_scene is not None:
            sc = build_scene(workspace, **(scene_options or {}))
            stride = max(1, int(round(scene_stride_s / dt))) if dt > 0 else 1
            idx = np.arange(0, n, stride)
            res = [sc.anatomy_distances(log["q"][k]) for k in idx]
            hits = np.array([bool(r.collision) for r in res])
            if geoms_hit is not None:
                for r in res:
                    geoms_hit.update(g for g, d in zip(r.geom, r.distance_m) if d < 0.0)
            return _events(hits), float(hits.sum() * stride * dt)
    hit = np.zeros(n, dtype=bool)
    for arm, key in ((0, "1"), (1, "2")):
        tip, l = log["tip" + key], log["l" + key]
        depth = fla.row_dots(tip - entry_points[arm][None, :], l)  # tip depth past entry
        for s in np.linspace(0.0, 1.0, samples):
            back = s * np.maximum(depth - wall_allowance_m, 0.0)
            pts = tip - back[:, None] * l
            o = (pts - thorax.center) / thorax.semi_axes
            hit |= fla.row_dots(o, o) > 1.0
    return _events(hit), float(hit.sum() * dt)


#: the shaft's anatomy clearance is taken from its tooltip to this far short of the entry point
SHAFT_PORT_GAP_M = 5e-3
#: the anatomy-clearance keys of ``trial_metrics`` (mm; NaN without a mesh keep-out)
CLEARANCE_KEYS = tuple(f"min_anatomy_clearance_{p}_r{a}_mm" for p in ("tip", "shaft") for a in (1, 2))


#: anatomy clearances are taken every this many steps, then at every step around the smallest
CLEARANCE_STRIDE = 5


def _smallest(f: Any, n: int) -> float:
    """The smallest of f over the samples 0 .. n-1 (f maps an index array to values): every
    ``CLEARANCE_STRIDE`` samples, then every sample within a stride of the three smallest."""
    idx = np.arange(0, n, CLEARANCE_STRIDE)
    v = f(idx)
    best = float(v.min())
    for k in idx[np.argsort(v)[:3]]:
        win = np.arange(max(0, k - CLEARANCE_STRIDE), min(n, k + CLEARANCE_STRIDE + 1))
        best = min(best, float(f(win).min()))
    return best


def anatomy_clearances(log: dict[str, Array], preset: Any, entry_points: tuple[Array, Array],
                       workspace: Any = None) -> dict[str, float]:
    """Each arm's minimum anatomy clearance (mm, ``CLEARANCE_KEYS``): the smallest signed
    distance over the trial from the meshes of the preset's mesh keep-outs (any arm's), of the
    arm's tooltip and of its shaft inside the body; NaN when the preset has no mesh."""
    out = dict.fromkeys(CLEARANCE_KEYS, float("nan"))
    seen: dict[tuple[Any, ...], Any] = {}
    for spec in getattr(preset, "constraints", ()):
        d = dict(spec)
        if d.get("type") == "mesh":
            con = build_constraint(spec, workspace)
            seen.setdefault((con.file, con.side, con.units), con.mesh)
    if not seen or len(log["t"]) == 0:
        return out
    for a in (0, 1):
        tip, l = log[f"tip{a + 1}"], log[f"l{a + 1}"]
        length = np.maximum(fla.row_norms(tip - entry_points[a]) - SHAFT_PORT_GAP_M, 0.0)
        ct = cs = math.inf
        for m in seen.values():
            ct = min(ct, _smallest(lambda i, m=m, tip=tip: mesh_clearance(m, tip[i]), len(tip)))
            seg = lambda i, m=m, tip=tip, l=l, L=length: mesh_clearance(m, tip[i], l[i], L[i])  # noqa: E731
            cs = min(cs, _smallest(seg, len(tip)))
        out[f"min_anatomy_clearance_tip_r{a + 1}_mm"] = ct * 1e3
        out[f"min_anatomy_clearance_shaft_r{a + 1}_mm"] = cs * 1e3
    return out


def trial_metrics(
    log: dict[str, Array],
    meta: dict[str, Any],
    *,
    preset: Any,
    entry_points: tuple[Array, Array],
    thorax: Thorax,
    workspace: Any = None,
    scene_options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Every metric of one trial (SI inside, ``*_mm`` / ``*_n`` / ``*_s`` at this edge).

    ``scene_options`` go to ``vfkit.mjscene.build_scene`` (e.g. ``anatomy_mesh`` and
    ``mesh_units`` for a user's anatomy instead of the parametric thorax)."""
    length = float(meta["instrument_length_m"])
    t = log["t"]
    n = len(t)
    dt = float(meta["dt"])
    comp = meta.get("completion_time_s")
    end = n if comp is None else min(n, int(round(comp / dt)) + 1)
    err, ax, rad = guide_error_series(log, preset.r_guide_m)
    ss = shaft_distance_series(log, length)
    coll = ss < preset.r_min_m
    e1 = line_point_distances(log["tip1"], log["l1"], entry_points[0])
    e2 = line_point_distances(log["tip2"], log["l2"], entry_points[1])
    f2 = fla.row_norms(log["force2"])
    f1 = fla.row_norms(log["force1"])
    hit_geoms: set[str] = set()
    an_events, an_time = anatomy_collisions(
        log, entry_points=entry_points, thorax=thorax, workspace=workspace, geoms_hit=hit_geoms,
        scene_options=scene_options,
    )
    cavity_events, _ = anatomy_collisions(log, entry_points=entry_points, thorax=thorax)
    # LVF region (as in A3, whether or not it was enforced)
    out_r = np.maximum(rad - preset.r_max_m, 0.0)
    out_p = np.maximum(np.maximum(preset.d_pi_min_m - ax, ax - preset.d_pi_max_m), 0.0)
    lvf_v = np.maximum(out_r, out_p)
    inside = lvf_v <= 0.0
    first_in = int(np.argmax(inside)) if inside.any() else n
    lvf_after = float(lvf_v[first_in:].max()) if first_in < n else float("nan")
    return {
        "completion_time_s": float(comp) if comp is not None else float("nan"),
        "completed": comp is not None,
        "mean_error_mm": float(np.mean(np.abs(err[:end]))) * 1e3 if end > 0 else float("nan"),
        "shaft_collisions": _events(coll),
        "shaft_collision_time_s": float(coll.sum() * dt),
        "min_shaft_distance_mm": float(ss.min()) * 1e3 if n else float("nan"),
        "anatomy_collisions": an_events,
        "anatomy_collision_time_s": an_time,
        "anatomy_geoms_hit": sorted(hit_geoms),
        "cavity_wall_exits": cavity_events,
        "max_rcm_distance_mm": float(max(e1.max(), e2.max())) * 1e3 if n else float("nan"),
        "max_rcm_distance_mm_per_arm": [float(e1.max()) * 1e3, float(e2.max()) * 1e3] if n else [],
        "mean_force_n": float(f2.mean()) if n else float("nan"),
        "peak_force_n": float(f2.max()) if n else float("nan"),
        "peak_force_left_n": float(f1.max()) if n else float("nan"),
        "max_lvf_violation_mm": float(lvf_v.max()) * 1e3 if n else float("nan"),
        "max_lvf_violation_after_entry_mm": lvf_after * 1e3,
        "qp_failures": int(meta.get("qp_failures", 0)),
        "nonfinite_outputs": int(meta.get("nonfinite_outputs", 0)),
        "joint_limit_violations": int(meta.get("joint_limit_violations", 0)),
        "joint_limit_violation_rad": float(meta.get("joint_limit_violation_rad", 0.0)),
        "steps": n,
        "wall_s": float(meta.get("wall_s", float("nan"))),
        **anatomy_clearances(log, preset, entry_points, workspace),
    }
