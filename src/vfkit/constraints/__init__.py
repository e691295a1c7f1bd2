"""VFI constraints: one class per idea; the paper's LVF is a bundle of them."""

from vfkit.constraints.base import (
    CONSTRAINT_TYPES,
    CompiledConstraint,
    KernelSpec,
    RowConstraint,
    VFIConstraint,
    Zone,
    register_constraint,
    stacked_K,
)
from vfkit.constraints.entry_sphere import EntryPointSpeed, EntrySphere
from vfkit.constraints.joint_limits import JointLimits
from vfkit.constraints.lvf import LVFCylinder, LVFPlane
from vfkit.constraints.mesh import MeshKeepOut, TriMesh
from vfkit.constraints.pairs import (
    LineLine,
    LinePoint,
    Motion,
    PlanePoint,
    PointLine,
    PointPlane,
    PointPoint,
    SegmentSegment,
)
from vfkit.constraints.plane import MovingPlaneSide, SinusoidalOffset, TooltipPlane, moving_plane
from vfkit.constraints.shaft_shaft import ShaftShaft

__all__ = [
    "CONSTRAINT_TYPES",
    "CompiledConstraint",
    "KernelSpec",
    "register_constraint",
    "EntryPointSpeed",
    "EntrySphere",
    "JointLimits",
    "LVFCylinder",
    "LVFPlane",
    "MeshKeepOut",
    "LineLine",
    "LinePoint",
    "Motion",
    "PlanePoint",
    "PointLine",
    "PointPlane",
    "PointPoint",
    "SegmentSegment",
    "MovingPlaneSide",
    "RowConstraint",
    "ShaftShaft",
    "SinusoidalOffset",
    "TooltipPlane",
    "TriMesh",
    "VFIConstraint",
    "Zone",
    "moving_plane",
    "stacked_K",
]
