"""The generated mesh suite: closed-loop drives of R2's tooltip and shaft into generated meshes.

Each mesh (``vfkit.constraints.mesh.generate``: creases of 20-170 degrees, concave corners of
two and three planes, pits, saddles, bowls, slabs thinner than ``2 d_safe``; fine and coarse,
some with noise) is written as a float64 OBJ (m) or a float32 binary STL (mm), placed rigidly
at random near R2's tooltip, and loaded as a user's file. Each drive moves R2's target from
the start 8 mm into the mesh beyond one of its features, along its crease or rim while
pressing, then to a point of free space at least ``d_safe + 0.5 mm`` from the mesh (the
reach target), and holds it. The tooltip (d_safe 2 mm) and the last 40 mm of the shaft
(d_safe 1 mm) each have a mesh keep-out (preset A1 plus these two, the compiled step, 1 ms).
Tip drives come tip first (the free side towards the shaft), shaft drives broadside.

Measured per step: the exact clearance of the tooltip and of the shaft (the rows' distances
are each feature's exact distance; their minimum is the mesh's), QP failures, steps over the
row budget; per drive: the worst margin (clearance - d_safe) and whether the tooltip got
within 0.1 mm of its reach target. ``python -m vfkit.safety.mesh_suite --meshes 60 --drives
18 --jobs 2`` runs the suite and prints its summary (docs/anatomy.md).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.constraints.mesh.generate import (
    GeneratedMesh,
    generate_mesh,
    random_rotation,
    write_obj,
    write_stl,
)
from vfkit.quat import Array

DT = 1e-3
TIP_D_M, SHAFT_D_M, SHAFT_L_M = 2e-3, 1e-3, 0.04
TOL_M = 5e-5
REACH_M = 1e-4
#: also run each drive without the keep-outs (how near the target the tool gets unhindered)
FREE_RUNS = False
#: the drive's schedule (s): into the feature, hold, along it, to the reach target, hold
T_INTO, T_HOLD, T_ALONG, T_REACH, T_END = 0.6, 0.8, 1.3, 1.8, 2.8


def _tri_dist(P: Array, tri: Array) -> Array:
    """Distance from each point of P (n x 3) to the triangles (f x 3 x 3): n values (brute force)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    out = np.full(len(P), np.inf)
    ab, ac = b - a, c - a
    n = np.cross(ab, ac)
    nn = np.einsum("ij,ij->i", n, n)
    for k, p in enumerate(P):
        ap = p - a
        # the projection's barycentric coordinates
        s = np.einsum("ij,ij->i", np.cross(ap, ac), n) / nn
        t = np.einsum("ij,ij->i", np.cross(ab, ap), n) / nn
        inside = (s >= 0) & (t >= 0) & (s + t <= 1)
        dplane = np.abs(np.einsum("ij,ij->i", ap, n)) / np.sqrt(nn)
        best = np.where(inside, dplane, np.inf)
        for u, v in ((a, b), (b, c), (c, a)):
            e = v - u
            h = np.clip(np.einsum("ij,ij->i", p - u, e) / np.einsum("ij,ij->i", e, e), 0.0, 1.0)
            q = u + h[:, None] * e
            best = np.minimum(best, np.sqrt(((p - q) ** 2).sum(axis=1)))
        out[k] = best.min()
    return out


def _inside(p: Array, tri: Array) -> bool:
    """Whether p is inside the closed mesh (the parity of a ray's crossings along a random
    direction)."""
    d = np.array([0.5773, 0.5774, 0.5775])
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    e1, e2 = b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-18
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = p - a
    u = np.einsum("ij,ij->i", s, h) * inv
    q = np.cross(s, e1)
    v = (q @ d) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    return bool(hit.sum() % 2 == 1)


def _frame(ws: Any) -> tuple[Array, Array, Array]:
    s = ws.robots[1].state(ws.q0[6:])
    side = np.cross(s.l, [0.0, 0.0, 1.0])
    return s.t.copy(), s.l / np.linalg.norm(s.l), side / np.linalg.norm(side)


def _placement(g: GeneratedMesh, fi: int, shaft: bool, rng: np.random.Generator, ws: Any
               ) -> tuple[GeneratedMesh, Array]:
    """The mesh placed so that feature fi lies 8 mm from R2's tooltip, its free side facing
    the tool (tip first, or broadside for a shaft drive), spun at random about it."""
    t2, l2, side = _frame(ws)
    perp = random_rotation(rng) @ side
    perp -= (perp @ l2) * l2
    perp /= np.linalg.norm(perp)
    phi = math.pi / 2 if shaft else math.radians(float(rng.uniform(0.0, 60.0)))
    w = -l2 * math.cos(phi) + perp * math.sin(phi)
    f = g.features[fi]
    # a rotation taking f.up to w, then a random spin about w
    R0 = _align(f.up, w)
    ang = float(rng.uniform(0, 2 * math.pi))
    Rm = _axis_angle(w, ang) @ R0
    p_w = t2 - 8e-3 * w
    return g.placed(Rm, p_w - Rm @ f.point), w


def _axis_angle(k: Array, a: float) -> Array:
    k = k / np.linalg.norm(k)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


def _align(a: Array, b: Array) -> Array:
    """A rotation taking unit a to unit b."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v = np.cross(a, b)
    s, c = float(np.linalg.norm(v)), float(a @ b)
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return _axis_angle(axis, math.pi)
    return _axis_angle(v, math.atan2(s, c))


def _shaft_points(tip: Array, port: Array) -> Array:
    """Points every 0.5 mm along the last ``SHAFT_L_M`` of a shaft whose axis runs from the
    port through ``tip``."""
    u = (tip - port) / np.linalg.norm(tip - port)
    return tip - np.linspace(0.0, SHAFT_L_M, 81)[:, None] * u


def _free(g: GeneratedMesh, tip: Array, port: Array, tip_m: float, shaft_m: float) -> bool:
    """Whether the tooltip at ``tip`` is ``tip_m`` and its shaft (axis through the port)
    ``shaft_m`` clear of the mesh, outside it."""
    tri = g.V[g.F]
    if float(_tri_dist(tip[None], tri)[0]) < tip_m or _inside(tip, tri):
        return False
    pts = _shaft_points(tip, port)
    return bool(_tri_dist(pts, tri).min() >= shaft_m) and not any(_inside(p, tri) for p in pts[::10])


def _along_end(f: Any, w: Array) -> Array:
    """Where the drive's slide along the feature ends (on the mesh): 10 mm along its crease
    or rim, or (a vertex) the feature itself."""
    return f.point + (10e-3 * f.along if np.linalg.norm(f.along) > 0 else 0.0 * w)


def _reach_target(g: GeneratedMesh, fi: int, w: Array, port: Array, rng: np.random.Generator) -> Array | None:
    """A point of free space d_safe + 0.5 .. 4 mm from the mesh, 2-8 mm from a free point p0 a
    few mm off where the slide along the feature ends (towards the tool's side, w), joined to
    p0 by a straight path on which the tooltip and the shaft (its axis through the port) stay
    d_safe + 0.5 mm clear: a place a tool pressed there can reach unless walled off. None
    when none is found in 40 draws."""
    tri = g.V[g.F]
    f = g.features[fi]
    end = _along_end(f, w)
    for h in (3e-3, 5e-3, 7e-3, 9e-3):
        p0 = end + h * w
        if _free(g, p0, port, TIP_D_M + 0.5e-3, SHAFT_D_M + 0.5e-3):
            break
    else:
        return None
    for _ in range(40):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        if d @ w < 0.5:
            d = d - (d @ w) * w + 0.8 * w
            d /= np.linalg.norm(d)
        p = p0 + float(rng.uniform(2e-3, 8e-3)) * d
        clear = float(_tri_dist(p[None], tri)[0])
        if clear > TIP_D_M + 4e-3:
            continue
        if all(_free(g, p0 + s * (p - p0), port, TIP_D_M + 0.5e-3, SHAFT_D_M + 0.5e-3)
               for s in np.linspace(0.0, 1.0, 11)[1:]):
            return p
    return None


def _through_port(goal: Array, port: Array, u0: Array, r0: Array) -> Array:
    """The tool's orientation at ``goal`` with its axis through the port: r0 turned by the
    rotation taking the start's axis direction u0 to the goal's (a pose the entry sphere
    allows, so the target can be reached exactly)."""
    from vfkit.quat import axis_angle, qmul

    u = (goal - port) / np.linalg.norm(goal - port)
    ax = np.cross(u0, u)
    s = float(np.linalg.norm(ax))
    if s < 1e-15:
        return r0
    return qmul(axis_angle(ax / s, math.atan2(s, float(u0 @ u))), r0)


def _goals(t2: Array, f: Any, w: Array, target: Array | None) -> tuple[Array, Array]:
    """The target's schedule (times, points): into the feature, hold, along, reach, hold."""
    into = f.point - 8e-3 * w
    along = _along_end(f, w) - 6e-3 * w
    goals = [(0.0, t2), (T_INTO, into), (T_HOLD, into), (T_ALONG, along)]
    goals += [(T_REACH, target), (T_END, target)] if target is not None else [(T_END, along)]
    return np.array([x[0] for x in goals]), np.array([x[1] for x in goals])


def _loop(ws: Any, extra: list[Any], times: Array, pts: Array, measure: Any = None) -> tuple[Array, int]:
    """R2's target along (times, pts), R1 held, preset A1 plus ``extra``: (the tooltip at the
    end, QP failures); ``measure(states, t)`` after each step."""
    from vfkit.controller import OPTIMAL
    from vfkit.objectives import Pose
    from vfkit.presets import get_preset, make_controller

    ctrl = make_controller(get_preset("A1"), ws, extra_constraints=extra)
    q = ws.q0.copy()
    s0 = ctrl.states(q)
    hold = [Pose(s.t.copy(), s.r.copy()) for s in s0]
    port = np.asarray(ws.entry_points[1], dtype=float)
    u0 = (s0[1].t - port) / np.linalg.norm(s0[1].t - port)
    fails = 0
    for k in range(int(round(T_END / DT))):
        t = k * DT
        goal = np.array([np.interp(t, times, pts[:, i]) for i in range(3)])
        res = ctrl.step(q, t, [hold[0], Pose(goal, _through_port(goal, port, u0, hold[1].r))])
        if res.status != OPTIMAL:
            fails += 1
        if measure is not None:
            measure(res.states if res.states else ctrl.states(q), t)
        q = q + DT * res.q_dot
    return ctrl.states(q)[1].t.copy(), fails


def drive(ws: Any, path: str, units: str, g: GeneratedMesh, fi: int, shaft: bool, target: Array | None,
          w: Array) -> dict[str, Any]:
    """One closed-loop drive (module docstring), and for a reach target the same drive without
    the keep-outs: its measures as plain data."""
    from vfkit.constraints.mesh import MeshKeepOut

    tip = MeshKeepOut(file=path, units=units, arm=1, part="tip", d_safe_m=TIP_D_M, influence_m=0.008,
                      eta=20.0, max_rows=6)
    sh = MeshKeepOut(file=path, units=units, arm=1, part="shaft", d_safe_m=SHAFT_D_M, influence_m=0.006,
                     eta=20.0, max_rows=6, length_m=SHAFT_L_M)
    f = g.features[fi]
    t2 = ws.robots[1].state(ws.q0[6:]).t.copy()
    times, pts = _goals(t2, f, w, target)
    worst = [math.inf, math.inf]

    def measure(st: Any, t: float) -> None:
        worst[0] = min(worst[0], tip.nearest(st, t) - TIP_D_M)
        worst[1] = min(worst[1], sh.nearest(st, t) - SHAFT_D_M)

    end, fails = _loop(ws, [tip, sh], times, pts, measure)
    reach = free = None
    if target is not None:
        reach = float(np.linalg.norm(end - target))
        if FREE_RUNS:  # the same drive without the keep-outs: the target is reachable
            free = float(np.linalg.norm(_loop(ws, [], times, pts)[0] - target))
    return {
        "mesh": g.name, "kind": g.kind, "file": Path(path).suffix, "feature": f.kind, "shaft_drive": shaft,
        "worst_tip_margin_m": worst[0], "worst_shaft_margin_m": worst[1], "qp_failures": fails,
        "tip_budget_hits": tip.budget_hits, "shaft_budget_hits": sh.budget_hits,
        "steps": int(round(T_END / DT)),
        "reach_m": reach, "free_run_to_target_m": free,
    }


def run_mesh(seed: int, drives: int, folder: str) -> list[dict[str, Any]]:
    """The drives of the mesh of ``seed`` (an OBJ for even seeds, an STL in mm for odd ones)."""
    from vfkit.workspace import build_workspace

    ws = build_workspace()
    rng = np.random.default_rng(np.random.SeedSequence([seed, 271]))
    from vfkit.constraints.mesh.generate import KINDS

    g0 = generate_mesh(seed, kind=KINDS[seed % len(KINDS)], d_safe_m=TIP_D_M)
    stl = (seed // len(KINDS)) % 2 == 1
    out = []
    port = np.asarray(ws.entry_points[1], dtype=float)
    t2 = ws.robots[1].state(ws.q0[6:]).t
    for k in range(drives):
        fi = k % len(g0.features)
        shaft = k % 3 == 2
        for _ in range(20):  # a placement whose start is clear of the mesh, tooltip and shaft
            g, w = _placement(g0, fi, shaft, rng, ws)
            if _free(g, t2, port, TIP_D_M + 1e-3, SHAFT_D_M + 1e-3):
                break
        else:
            continue
        target = _reach_target(g, fi, w, port, rng)
        name = f"{g0.name}-{k}"
        if stl:
            path = str(write_stl(Path(folder) / f"{name}.stl", g.V, g.F, scale=1000.0))
        else:
            path = str(write_obj(Path(folder) / f"{name}.obj", g.V, g.F))
        out.append(drive(ws, path, "mm" if stl else "m", g, fi, shaft, target, w))
    return out


def stress_mesh(spec: dict[str, Any], ws: Any, folder: str, q_start: Array | None = None) -> list[Any]:
    """A ``vfkit stress`` case's random mesh (``spec``: seed, arm 0/1, stl, max_rows): the
    generated mesh written to ``folder`` (a float32 STL in mm or a float64 OBJ), placed with a
    feature 4-10 mm in front of that arm's starting tooltip (the start clear of it), and its
    keep-outs on that arm's tooltip (d_safe 2 mm) and the last 40 mm of its shaft (1 mm).
    The start (``ws.q0`` and ``q_start``, a bumped start) is clear of the mesh: a start with
    the shaft through it could not be brought out. Empty when no clear placement is found."""
    from vfkit.constraints.mesh import MeshKeepOut

    rng = np.random.default_rng(np.random.SeedSequence([int(spec["seed"]), 613]))
    arm = int(spec["arm"])
    g0 = generate_mesh(int(spec["seed"]), d_safe_m=TIP_D_M)
    n0 = ws.robots[0].n

    def tip_at(q: Array) -> Array:
        return np.asarray(ws.robots[arm].state(q[:n0] if arm == 0 else q[n0:]).t, dtype=float)

    s = ws.robots[arm].state(ws.q0[:n0] if arm == 0 else ws.q0[n0:])
    starts = [tip_at(ws.q0)] + ([tip_at(np.asarray(q_start, dtype=float))] if q_start is not None else [])
    port = np.asarray(ws.entry_points[arm], dtype=float)
    l = s.l / np.linalg.norm(s.l)
    for _ in range(20):
        f = g0.features[int(rng.integers(len(g0.features)))]
        perp = rng.normal(size=3)
        perp -= (perp @ l) * l
        perp /= np.linalg.norm(perp)
        phi = math.radians(float(rng.uniform(0.0, 80.0)))
        w = -l * math.cos(phi) + perp * math.sin(phi)
        Rm = _axis_angle(w, float(rng.uniform(0, 2 * math.pi))) @ _align(f.up, w)
        g = g0.placed(Rm, s.t - float(rng.uniform(4e-3, 10e-3)) * w - Rm @ f.point)
        if all(_free(g, t, port, TIP_D_M + 1e-3, SHAFT_D_M + 1e-3) for t in starts):
            break
    else:
        return []
    name = f"stress-{int(spec['seed'])}"
    if spec["stl"]:
        path, units = str(write_stl(Path(folder) / f"{name}.stl", g.V, g.F, scale=1000.0)), "mm"
    else:
        path, units = str(write_obj(Path(folder) / f"{name}.obj", g.V, g.F)), "m"
    rows = int(spec["max_rows"])
    return [
        MeshKeepOut(file=path, units=units, arm=arm, part="tip", d_safe_m=TIP_D_M, influence_m=0.008,
                    eta=20.0, max_rows=rows, name=f"mesh.R{arm + 1}.tip.random"),
        MeshKeepOut(file=path, units=units, arm=arm, part="shaft", d_safe_m=SHAFT_D_M, influence_m=0.006,
                    eta=20.0, max_rows=rows, length_m=SHAFT_L_M, name=f"mesh.R{arm + 1}.shaft.random"),
    ]


def summarize(drives: list[dict[str, Any]], wall_s: float) -> dict[str, Any]:
    """The suite's numbers: drives, meshes, crossings, worst margins and their spread, QP
    failures, steps over the row budget, reach."""
    tipm = np.array([d["worst_tip_margin_m"] for d in drives]) * 1e3
    shm = np.array([d["worst_shaft_margin_m"] for d in drives]) * 1e3
    worst = np.minimum(tipm, shm)
    reach = [d["reach_m"] for d in drives if d["reach_m"] is not None]
    q = [0, 1, 5, 25, 50]
    return {
        "drives": len(drives), "meshes": len({d["mesh"] for d in drives}),
        "stl_drives": sum(d["file"] == ".stl" for d in drives),
        "steps": sum(d["steps"] for d in drives), "wall_s": wall_s,
        "drives_crossing_beyond_0.05mm": int((worst < -TOL_M * 1e3).sum()),
        "worst_margin_mm": float(worst.min()),
        "worst_tip_margin_mm_percentiles": dict(zip(map(str, q), np.percentile(tipm, q).round(4).tolist())),
        "worst_shaft_margin_mm_percentiles": dict(zip(map(str, q), np.percentile(shm, q).round(4).tolist())),
        "qp_failures": sum(d["qp_failures"] for d in drives),
        "tip_steps_over_row_budget": sum(d["tip_budget_hits"] for d in drives),
        "shaft_steps_over_row_budget": sum(d["shaft_budget_hits"] for d in drives),
        "free_runs_to_target_worst_mm": 1e3 * max(d["free_run_to_target_m"] or 0.0 for d in drives),
        "reach_targets": len(reach), "reached_within_0.1mm": int(sum(r <= REACH_M for r in reach)),
        "worst_reach_mm": max(reach) * 1e3 if reach else None,
        "by_kind": {k: int(sum(d["kind"] == k for d in drives)) for k in sorted({d["kind"] for d in drives})},
    }


def run_suite(*, meshes: int, drives: int, seed: int = 0, jobs: int = 1, seeds: list[int] | None = None
              ) -> tuple[dict[str, Any], list[Any]]:
    """Run ``meshes`` meshes (seeds seed .. seed + meshes - 1, or ``seeds``) of ``drives``
    drives each."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder:
        seeds = list(range(seed, seed + meshes)) if seeds is None else list(seeds)
        meshes = len(seeds)
        if jobs == 1:
            parts = [run_mesh(s, drives, folder) for s in seeds]
        else:
            with ProcessPoolExecutor(max_workers=jobs) as ex:
                parts = list(ex.map(run_mesh, seeds, [drives] * meshes, [folder] * meshes))
    out = [d for p in parts for d in p]
    return summarize(out, time.perf_counter() - t0), out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="the generated mesh suite (docs/anatomy.md)")
    ap.add_argument("--meshes", type=int, default=60)
    ap.add_argument("--drives", type=int, default=18)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", default=None, help="a JSON file for every drive's numbers")
    ap.add_argument("--free-runs", action="store_true", help="each drive also without the keep-outs")
    a = ap.parse_args(argv)
    global FREE_RUNS
    FREE_RUNS = a.free_runs
    summary, drives = run_suite(meshes=a.meshes, drives=a.drives, seed=a.seed, jobs=a.jobs)
    print(json.dumps(summary, indent=1))
    if a.out:
        Path(a.out).write_text(json.dumps({"summary": summary, "drives": drives}, indent=1))
    return 0 if summary["drives_crossing_beyond_0.05mm"] == 0 and summary["qp_failures"] == 0 else 1


if __name__ == "__main__":  # pragma: no cover
    os.environ.setdefault("MUJOCO_GL", "egl")
    raise SystemExit(main())
