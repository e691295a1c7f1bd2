"""A preset as specs and as a controller: ``named_specs`` (the rows and terms its switches and
Table I values stand for), ``expand_preset`` (the same preset as nothing but specs) and
``make_controller`` (the two-arm ``Controller`` of a preset in a workspace).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from vfkit.constraints import JointLimits
from vfkit.controller import Controller
from vfkit.controller.servo import SERVO_PRESETS
from vfkit.presets.preset import Preset
from vfkit.presets.specs import build_constraint, build_objective


def _spec(**kv: Any) -> tuple[tuple[str, Any], ...]:
    return tuple(sorted(kv.items()))


def named_specs(preset: Preset) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
    """The constraint and objective specs the preset's named fixtures stand for (its
    ``entry_spheres``, ``shaft_shaft``, ``lvf`` and ``tgc`` switches and Table I values),
    in the controller's row order, then its own ``constraints``; the objective specs unless
    the preset gives its own ``objectives``. ``make_controller`` builds the controller from
    exactly these (``vfkit presets --expand NAME`` prints them as TOML)."""
    p = preset
    m = p.margin_mm
    cons: list[Any] = []
    if p.entry_spheres:
        for arm, port in ((1, "entry1"), (2, "entry2")):
            cons.append(_spec(type="entry_sphere", arm=arm, center=port, radius_mm=p.d_safe_rcm_mm,
                              eta=p.eta_rcm, margin_mm=m))
        for arm, port in ((1, "entry1"), (2, "entry2")):
            cons.append(
                _spec(type="entry_point_speed", arm=arm, center=port, speed_max_mm_s=p.rcm_speed_max_mm_s)
            )
    if p.shaft_shaft or p.lvf:
        cons.append(_spec(type="shaft_shaft", r_min_mm=p.r_min_mm, eta=p.eta_d, margin_mm=m))
    if p.lvf:
        cons.append(_spec(type="lvf_cylinder", r_max_mm=p.r_max_mm, eta=p.eta_d, margin_mm=m))
        cons.append(_spec(type="lvf_plane", side="min", offset_mm=p.d_pi_min_mm, eta=p.eta_d, margin_mm=m))
        cons.append(_spec(type="lvf_plane", side="max", offset_mm=p.d_pi_max_mm, eta=p.eta_d, margin_mm=m))
    cons.extend(p.constraints)
    if p.objectives:
        return tuple(cons), p.objectives
    g = p.gamma if p.tgc else 1.0
    w1, w2 = g * p.beta, g * (1.0 - p.beta)
    extra = 1.0 if (p.tgc and p.damping_reading == "literal") else 0.0
    objs = [
        _spec(type="pose_tracking", arm=1, weight=w1, alpha=p.alpha, eta=p.eta),
        _spec(type="pose_tracking", arm=2, weight=w2, alpha=p.alpha, eta=p.eta),
        _spec(type="damping", arms=(1,), weight=w1 + extra, lam=p.damping),
        _spec(type="damping", arms=(2,), weight=w2 + extra, lam=p.damping),
    ]
    if p.tgc:
        objs.append(
            _spec(type="guidance_cylinder", weight=1.0 - g, r_guide_mm=p.r_guide_mm, eta_guide=p.eta_guide)
        )
    return tuple(cons), tuple(objs)


def expand_preset(preset: Preset) -> Preset:
    """The same preset as nothing but specs: its switches off, every row and term listed in
    ``constraints`` and ``objectives`` (the controller it makes is the same)."""
    cons, objs = named_specs(preset)
    return dataclasses.replace(
        preset, entry_spheres=False, shaft_shaft=False, lvf=False, tgc=False, constraints=cons,
        objectives=objs,
    )


def make_controller(
    preset: Preset, workspace: Any, *, backend: str | None = None, extra_constraints: Any = ()
) -> Any:
    """The two-arm controller of a preset in a workspace (``vfkit.workspace.Workspace``),
    with ``extra_constraints`` (a user's ``RowConstraint`` s, docs/extending.md) appended.

    ``backend``: "compiled" (the numba kernel) or "reference" (dqrobotics); by default the
    ``VFKIT_BACKEND`` environment variable, else "compiled" (see ``Controller``)."""
    import os

    robots = workspace.robots
    cspecs, ospecs = named_specs(preset)
    ports = getattr(workspace, "ports", (True, True))
    if not all(ports):  # an arm without a port (a mechanical remote centre) has no entry rows
        entry = ("entry_sphere", "entry_point_speed")
        cspecs = tuple(
            sp for sp in cspecs if not (dict(sp).get("type") in entry and not ports[dict(sp)["arm"] - 1])
        )
    cons: list[Any] = [build_constraint(sp, workspace, where=f"{preset.name}.constraints") for sp in cspecs]
    objs: list[Any] = [build_objective(sp, workspace, where=f"{preset.name}.objectives") for sp in ospecs]
    cons.extend(extra_constraints)
    ctrl = Controller(
        robots=robots,
        constraints=cons,
        objectives=objs,
        joint_limits=JointLimits(robots, eta=preset.joint_limit_gain, q_dot_max=preset.q_dot_max),
        backend=backend or os.environ.get("VFKIT_BACKEND", "compiled"),
    )
    servos = getattr(workspace, "servos", None)
    if servos is not None and not all(m is None or m.is_ideal for m in servos):
        ctrl.set_servo(tuple(m or SERVO_PRESETS["ideal"] for m in servos))
    return ctrl

