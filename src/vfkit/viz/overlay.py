"""The virtual fixtures of one instant as drawable primitives (shared by render and demo).

Pure geometry from the two RobotStates and a preset: the LVF cylinder (radius r_max about
R1's shaft, between the planes pi_min and pi_max), the two planes, the guide cylinder
(radius r_guide) and the shaft-shaft closest points. Which ones exist follows the preset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vfkit.distances import segment_to_segment
from vfkit.presets import Preset
from vfkit.quat import Array
from vfkit.robots import RobotState


@dataclass(frozen=True)
class Cylinder:
    name: str
    center: Array  # m
    axis: Array  # unit
    radius_m: float
    half_length_m: float
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class Segment:
    name: str
    a: Array
    b: Array
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class Overlay:
    cylinders: tuple[Cylinder, ...]
    segments: tuple[Segment, ...]
    shaft_distance_m: float  # centre-line distance between the shaft segments
    guide_error_m: float  # signed radial error of R2's tooltip to the guide cylinder


LVF_RGBA = (0.25, 0.45, 1.0, 0.18)
PLANE_RGBA = (0.25, 0.45, 1.0, 0.35)
GUIDE_RGBA = (1.0, 0.85, 0.1, 0.35)
CLOSEST_RGBA = (1.0, 0.1, 0.1, 1.0)


def shaft_closest_points(s1: RobotState, s2: RobotState) -> tuple[float, Array, Array]:
    """(centre-line distance m, closest point on shaft 1, on shaft 2)."""
    z1 = np.zeros((3, s1.n))
    z2 = np.zeros((3, s2.n))
    sd = segment_to_segment(s1.shaft_start, s1.t, z1, z1, s2.shaft_start, s2.t, z2, z2)
    return float(np.sqrt(sd.value)), sd.c1, sd.c2


def guide_radial_error(s1: RobotState, s2: RobotState, r_guide_m: float) -> float:
    d = s2.t - s1.t
    radial = d - (d @ s1.l) * s1.l
    return float(np.linalg.norm(radial) - r_guide_m)


def build_overlay(states: tuple[RobotState, RobotState] | list[RobotState], preset: Preset) -> Overlay:
    s1, s2 = states[0], states[1]
    l1 = s1.l
    cyl: list[Cylinder] = []
    d_min, d_max = preset.d_pi_min_m, preset.d_pi_max_m
    mid = s1.t + 0.5 * (d_min + d_max) * l1
    half = 0.5 * (d_max - d_min)
    if preset.has_lvf:
        cyl.append(Cylinder("lvf_cylinder", mid, l1, preset.r_max_m, half, LVF_RGBA))
        for nm, d in (("plane_min", d_min), ("plane_max", d_max)):
            cyl.append(Cylinder(nm, s1.t + d * l1, l1, 1.15 * preset.r_max_m, 2e-4, PLANE_RGBA))
    if preset.has_guidance:
        cyl.append(Cylinder("guide_cylinder", mid, l1, preset.r_guide_m, half, GUIDE_RGBA))
    dist, c1, c2 = shaft_closest_points(s1, s2)
    segs = (Segment("shaft_closest", c1, c2, CLOSEST_RGBA),) if preset.has_shaft_avoidance else ()
    return Overlay(tuple(cyl), segs, dist, guide_radial_error(s1, s2, preset.r_guide_m))
